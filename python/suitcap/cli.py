"""``suitcap`` command line (console script ``suitcap = suitcap.cli:main``).

Subcommands are registered in :data:`COMMANDS` as
``name -> (add_arguments(parser), run(args) -> int, help)``.
"""

from __future__ import annotations

import argparse
import sys

from .body.cli import HELP as _BODY_HELP
from .body.cli import add_arguments as _add_body
from .body.cli import run as _run_body
from .calibrate.cli import HELP as _CALIBRATE_HELP
from .calibrate.cli import add_arguments as _add_calibrate
from .calibrate.cli import run as _run_calibrate
from .compare import HELP as _COMPARE_HELP
from .compare import add_arguments as _add_compare
from .compare import run as _run_compare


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
    p.add_argument(
        "--truth", "--capture", dest="truth", required=True, help="capture folder with truth/ (--capture: old name)"
    )
    p.add_argument("--run", required=True, help="pipeline output folder")
    p.add_argument("--json", help="write the full result JSON here (atomically)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--c3d", help="C3D to score (fitted model / hole filling); default RUN/trajectories.c3d if present")
    g.add_argument("--no-c3d", action="store_true", help="do not score a C3D")


def _run_eval(a: argparse.Namespace) -> int:
    from . import eval as E

    try:
        r = E.evaluate(a.truth, a.run, c3d=None if a.no_c3d else (a.c3d or "auto"))
    except E.EvalError as e:
        print(f"suitcap eval: {e}", file=sys.stderr)
        return 1
    print(E.format_table(r))
    if a.json:
        E.write_json_atomic(a.json, r)
    return 0


# --------------------------------------------------------------------------
# studio
# --------------------------------------------------------------------------
def _add_studio(p: argparse.ArgumentParser) -> None:
    p.add_argument("--preset", default="demo", help="tiny | demo | bench (docs/studio.md)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output capture folder")
    p.add_argument("--config", help="YAML file of parameters overriding the preset")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override one parameter (VALUE is YAML, e.g. --set cameras=4 --set crop=[800,600]); repeatable",
    )
    p.add_argument("--styles-file", action="append", default=[], help="user glyph styles (TTF/OTF or YAML), repeatable")
    p.add_argument("--list", action="store_true", help="print the preset's resolved parameters and exit")
    p.add_argument("--force", action="store_true", help="replace a studio capture in a non-empty output folder")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def _run_studio(a: argparse.Namespace) -> int:
    import json

    import yaml

    from .studio import studio as S

    over = {}
    try:
        if a.config:
            try:
                with open(a.config, encoding="utf-8") as fh:
                    doc = yaml.safe_load(fh)
            except (OSError, yaml.YAMLError) as e:
                raise S.StudioError(f"{a.config}: cannot read the parameter file: {e}") from None
            if doc is not None and not isinstance(doc, dict):
                raise S.StudioError(f"{a.config}: expected a mapping of parameters")
            over.update(doc or {})
        for kv in a.set:
            if "=" not in kv:
                raise S.StudioError(f"--set {kv!r}: expected KEY=VALUE")
            k, v = kv.split("=", 1)
            try:
                over[k.strip()] = yaml.safe_load(v)
            except yaml.YAMLError as e:
                raise S.StudioError(f"--set {k}: bad value {v!r}: {e}") from None
        if a.styles_file:
            from .studio import glyphs

            for f in a.styles_file:
                glyphs.load_user_styles(f)
        if a.list:
            print(json.dumps(S.resolve_params(a.preset, over), indent=2))
            return 0
        s = S.generate(a.out, a.preset, seed=a.seed, overrides=over, force=a.force, progress=not a.quiet)
    except ValueError as e:
        print(f"suitcap studio: {e}", file=sys.stderr)
        return 1
    print(
        f"wrote {a.out}: {len(s['cameras'])} cameras x {len(s['frames'])} frames at {s['width']}x{s['height']}, "
        f"suit {s['suit']['name']} ({s['suit']['corners']} corners, {s['suit']['codes']} codes), "
        f"{s['render_s_per_image']:.3f} s per image"
    )
    return 0


COMMANDS = {
    "studio": (_add_studio, _run_studio, "render a synthetic studio capture (anny actor in a suit)"),
    "synth": (_add_synth, _run_synth, "generate synthetic captures"),
    "eval": (_add_eval, _run_eval, "score a run folder against a capture's truth"),
    "calibrate": (_add_calibrate, _run_calibrate, _CALIBRATE_HELP),
    "compare": (_add_compare, _run_compare, _COMPARE_HELP),
    "body": (_add_body, _run_body, _BODY_HELP),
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
