"""``suitcap`` command line (console script ``suitcap = suitcap.cli:main``).

Subcommands are registered in :data:`COMMANDS` as
``name -> (add_arguments(parser), run(args) -> int, help)``.
"""

from __future__ import annotations

import argparse
import sys


# --------------------------------------------------------------------------
# synth
# --------------------------------------------------------------------------
def _add_synth(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="generator", metavar="GENERATOR", required=True)
    q = sub.add_parser("patch", help="planar / bent coded checkerboard patch seen by a small rig")
    from .synth import patch as P  # light: numpy/cv2/PIL only

    d = P.DEFAULTS
    q.add_argument("--out", required=True, help="output capture folder")
    q.add_argument("--seed", type=int, default=0)
    q.add_argument("--cameras", type=int, default=d["cameras"])
    q.add_argument("--frames", type=int, default=d["frames"])
    q.add_argument("--width", type=int, default=d["width"])
    q.add_argument("--height", type=int, default=d["height"])
    q.add_argument("--cols", type=int, default=d["cols"], help="squares across incl. outer ring")
    q.add_argument("--rows", type=int, default=d["rows"], help="squares down incl. outer ring")
    q.add_argument("--square-mm", type=float, default=d["square_mm"])
    q.add_argument(
        "--bend-mm", type=float, default=d["bend_mm"], help="cylinder radius around the vertical axis; 0 = planar"
    )
    q.add_argument("--noise", type=float, default=d["noise"], help="sensor noise sigma, grey levels")
    q.add_argument("--blur", type=float, default=d["blur"], help="Gaussian defocus sigma, px")
    q.add_argument("--format", choices=sorted(P.FORMATS), default=d["format"])
    q.add_argument("--bayer", choices=P.BAYER_PATTERNS, default=d["bayer"])
    q.add_argument("--font", default=d["font"], help="TTF font for the codes")
    q.add_argument("--supersample", type=int, default=d["supersample"], help="sub-pixel rays per axis (anti-aliasing)")
    q.add_argument("--force", action="store_true", help="overwrite a non-empty output folder")
    q.add_argument("--quiet", action="store_true", help="no progress lines")


def _run_synth(a: argparse.Namespace) -> int:
    from .synth import patch as P

    if a.generator != "patch":
        raise SystemExit(f"unknown generator {a.generator}")
    try:
        s = P.generate(
            a.out,
            seed=a.seed,
            force=a.force,
            progress=not a.quiet,
            cameras=a.cameras,
            frames=a.frames,
            width=a.width,
            height=a.height,
            cols=a.cols,
            rows=a.rows,
            square_mm=a.square_mm,
            bend_mm=a.bend_mm,
            noise=a.noise,
            blur=a.blur,
            format=a.format,
            bayer=a.bayer,
            font=a.font,
            supersample=a.supersample,
        )
    except FileExistsError as e:
        print(f"suitcap synth patch: {e}", file=sys.stderr)
        return 2
    print(
        f"wrote {s['out_dir']}: {len(s['cameras'])} cameras x {len(s['frames'])} frames, "
        f"{s['num_corners']} corners, {s['num_codes']} codes, {s['seconds']:.1f} s"
    )
    return 0


# --------------------------------------------------------------------------
# eval
# --------------------------------------------------------------------------
def _add_eval(p: argparse.ArgumentParser) -> None:
    p.add_argument("--capture", required=True, help="capture folder (with truth/)")
    p.add_argument("--run", required=True, help="pipeline output folder")
    p.add_argument("--json", help="write the full result JSON here (atomically)")


def _run_eval(a: argparse.Namespace) -> int:
    from . import eval as E

    r = E.evaluate(a.capture, a.run)
    print(E.format_table(r))
    if a.json:
        E.write_json_atomic(a.json, r)
    return 0


COMMANDS = {
    "synth": (_add_synth, _run_synth, "generate synthetic captures"),
    "eval": (_add_eval, _run_eval, "score a run folder against a capture's truth"),
}


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="suitcap", description="suitcap tools")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (add, run, help_) in COMMANDS.items():
        sp = sub.add_parser(name, help=help_, description=help_)
        add(sp)
        sp.set_defaults(_run=run)
    return ap


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return int(args._run(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
