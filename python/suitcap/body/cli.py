"""``suitcap body init | refine | fill | run | eval`` (docs/body.md "The suitcap body command")."""

from __future__ import annotations

import argparse
import json
import os
import sys

HELP = "actor body model and complete meshes: register, refine, fill holes (paper §5)"


def _frames(spec: str | None):
    """'a:b' (b exclusive) or 'a,b,c' → a set of frame numbers; None → all."""
    if not spec:
        return None
    try:
        if ":" in spec:
            a, b = spec.split(":", 1)
            return set(range(int(a or 0), int(b)))
        return {int(x) for x in spec.split(",") if x.strip()}
    except ValueError:
        raise SystemExit(f"suitcap body: --frames {spec!r}: expected A:B or a comma-separated list") from None


def _points_args(p: argparse.ArgumentParser, what: str = "") -> None:
    g = p.add_mutually_exclusive_group(required=(what == ""))
    g.add_argument(
        f"--{what}run", dest=f"{what.replace('-', '_')}run", help="a suitcap-run output folder (frames/*.json)"
    )
    g.add_argument(
        f"--{what}truth-points",
        dest=f"{what.replace('-', '_')}truth_points",
        help="a studio capture: its truth corners seen by >= --min-cameras cameras, as labeled points",
    )
    p.add_argument(f"--{what}frames", dest=f"{what.replace('-', '_')}frames", help="frames to use: A:B or a,b,c")


def _joints_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--joints",
        default="16",
        choices=["16", "16-three-spine", "18-twist"],
        help="the model's joints: the paper's 16 (default), or 16 plus a forearm twist joint per arm",
    )


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="body_command", metavar="STEP", required=True)

    def common(sp):
        sp.add_argument("--min-cameras", type=int, default=2, help="truth points: cameras that must see a corner")
        sp.add_argument("--noise-mm", type=float, default=0.0, help="truth points: Gaussian noise added (mm)")
        sp.add_argument("--quiet", action="store_true")

    sp = sub.add_parser("init", help="register the corners to anny (phenotype unknown), close the seams")
    _points_args(sp)
    sp.add_argument("--topology", required=True, help="the suit's suit/topology.json")
    sp.add_argument("--out", required=True, help="the initial actor model (JSON) to write")
    _joints_arg(sp)
    common(sp)

    sp = sub.add_parser("refine", help="refine the model on a training sequence (L_A, eq. 5-7)")
    _points_args(sp)
    sp.add_argument("--model", required=True)
    sp.add_argument("--out", required=True)
    sp.add_argument("--rounds", type=int, default=100, help="most alternations (paper: 50-100)")
    sp.add_argument("--threads", type=int, default=2)
    _modes_arg(sp)
    sp.add_argument("--report", help="write the refinement report (JSON) here")
    sp.add_argument(
        "--paper-weights",
        action="store_true",
        help="lambda_g = 1000, lambda_J = 1 against the mean L_f literally (default: divided by the "
        "point count; docs/body.md)",
    )
    common(sp)

    sp = sub.add_parser("fill", help="fill the holes of a sequence: meshes, C3D, pictures")
    _points_args(sp)
    sp.add_argument("--model", required=True, help="a (refined) actor model")
    sp.add_argument("--out", required=True, help="output folder: meshes/, trajectories.c3d, pictures/, body.json")
    sp.add_argument("--inpainter", default="laplacian", choices=["laplacian", "lbs"])
    sp.add_argument("--fps", type=float, default=30.0)
    sp.add_argument("--capture", help="a capture folder (rig/, images/): draw the meshes over its images")
    sp.add_argument("--cameras", default="", help="cameras to draw over (comma-separated; default: two)")
    sp.add_argument("--picture-frames", default="", help="frames to draw (comma-separated; default: first)")
    _set_arg(sp)
    common(sp)

    sp = sub.add_parser("run", help="init + refine + fill in one folder (skips steps whose output exists)")
    _points_args(sp)
    _points_args(sp, "train-")
    sp.add_argument("--topology", required=True)
    sp.add_argument("--out", required=True)
    sp.add_argument("--rounds", type=int, default=100)
    sp.add_argument("--threads", type=int, default=2)
    sp.add_argument("--fps", type=float, default=30.0)
    sp.add_argument("--capture", help="draw the meshes over this capture's images")
    sp.add_argument("--cameras", default="")
    sp.add_argument("--picture-frames", default="")
    _modes_arg(sp)
    sp.add_argument("--overwrite", action="store_true", help="redo every step")
    _joints_arg(sp)
    common(sp)

    sp = sub.add_parser("eval", help="score models and filled corners against a studio capture's truth")
    sp.add_argument("--truth", required=True, help="the studio capture of the held-out test sequence")
    sp.add_argument("--models", nargs="+", required=True, help="NAME=MODEL.json (e.g. initial=... refined=...)")
    sp.add_argument("--frames")
    sp.add_argument(
        "--hide-chest-mm",
        type=float,
        default=0.0,
        help="also hide every corner within this distance of the chest's centre in every frame",
    )
    sp.add_argument("--json", help="write the scores here")
    _set_arg(sp)
    common(sp)


def _modes_arg(sp):
    sp.add_argument(
        "--modes",
        type=int,
        default=None,
        help="displacement modes learned from the training points and stored in the model (default 8; 0: none; "
        'docs/body.md "Displacement modes")',
    )
    sp.add_argument(
        "--modes-iterations",
        type=int,
        default=None,
        help="missing-data refits of the modes on the observed displacements (default 60; 0: the hole-filled PCA "
        "alone)",
    )


def _set_arg(sp):
    sp.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help='an inpainter option (docs/body.md "The inpainters"), e.g. --set pose_prior=100; repeatable',
    )


def _inpainter_options(a) -> dict:
    opts = {}
    for kv in a.set:
        k, sep, v = kv.partition("=")
        if not sep or not k.strip():
            raise ValueError(f"--set {kv!r}: expected KEY=VALUE")
        opts[k.strip()] = v.strip()
    return opts


def _load(a, prefix=""):
    from .run import load_points

    pre = prefix.replace("-", "_")
    return load_points(
        run=getattr(a, f"{pre}run"),
        truth=getattr(a, f"{pre}truth_points"),
        min_cameras=a.min_cameras,
        noise_mm=a.noise_mm,
        frames=_frames(getattr(a, f"{pre}frames")),
    )


def _pictures(a, model_path, pts, xyz, out):
    from .pictures import draw_observed_mesh, draw_over_images

    frames = [int(x) for x in a.picture_frames.split(",") if x.strip()] or [pts.frames[0]]
    paths = []
    model = __import__("suitcap.body.model", fromlist=["read_model"]).read_model(model_path)
    for f_no in frames:
        if f_no not in pts.frames:
            raise SystemExit(f"suitcap body: --picture-frames: frame {f_no} is not in the sequence")
        k = pts.frames.index(f_no)
        paths.append(
            draw_observed_mesh(
                model, pts.ids[k], pts.xyz[k], xyz[k], os.path.join(out, "pictures", f"observed_{f_no:06d}.png")
            )
        )
        if a.capture:
            cams = [c for c in a.cameras.split(",") if c.strip()] or None
            paths += draw_over_images(model, xyz[k], a.capture, f_no, cams, os.path.join(out, "pictures"))
    return paths


def run(a) -> int:
    from .register import RegistrationError
    from .run import BodyError, fill, fit_error, init_model, refine_model

    try:
        if a.body_command == "init":
            init_model(_load(a), a.topology, a.out, quiet=a.quiet, joints=a.joints)
        elif a.body_command == "refine":
            rep = refine_model(
                a.model,
                _load(a),
                a.out,
                {"max_rounds": a.rounds, "num_threads": a.threads},
                quiet=a.quiet,
                paper_weights=a.paper_weights,
                modes=a.modes,
                modes_iterations=a.modes_iterations,
            )
            if a.report:
                from .run import _atomic_json

                _atomic_json(a.report, rep)
            print(
                f"body refine: {a.out}: fit RMS {rep['initial_rms_mm']:.2f} -> {rep['final_rms_mm']:.2f} mm in "
                f"{len(rep.get('rounds', []))} rounds, {rep['seconds']:.0f} s"
            )
        elif a.body_command == "fill":
            pts = _load(a)
            rep, xyz, _ = fill(a.model, pts, a.out, a.inpainter, a.fps, options=_inpainter_options(a), quiet=a.quiet)
            rep["pictures"] = _pictures(a, a.model, pts, xyz, a.out)
            from .run import _atomic_json

            _atomic_json(os.path.join(a.out, "body.json"), rep)
        elif a.body_command == "run":
            from .run import _atomic_json

            os.makedirs(a.out, exist_ok=True)
            pts = _load(a)
            train = _load(a, "train-") if (a.train_run or a.train_truth_points) else pts
            init = os.path.join(a.out, "actor-initial.json")
            refined = os.path.join(a.out, "actor.json")
            summary = {"format": "suitcap.body-summary", "version": 1}
            if a.overwrite or not os.path.exists(init):
                _, summary["init"] = init_model(train, a.topology, init, quiet=a.quiet, joints=a.joints)
            if a.overwrite or not os.path.exists(refined):
                summary["refine"] = refine_model(
                    init,
                    train,
                    refined,
                    {"max_rounds": a.rounds, "num_threads": a.threads},
                    quiet=a.quiet,
                    modes=a.modes,
                    modes_iterations=a.modes_iterations,
                )
            summary["fill"], xyz, _ = fill(refined, pts, a.out, "laplacian", a.fps, quiet=a.quiet)
            summary["fit_error_mm"] = {
                n: fit_error(m, pts)["rms_mm"] for n, m in (("initial", init), ("refined", refined))
            }
            summary["pictures"] = _pictures(a, refined, pts, xyz, a.out)
            summary["outputs"] = {
                "meshes": "meshes/{frame:06d}.ply",
                "c3d": "trajectories.c3d",
                "model": "actor.json",
                "initial_model": "actor-initial.json",
                "pictures": "pictures/",
            }
            _atomic_json(os.path.join(a.out, "body.json"), summary)
            fe = summary["fit_error_mm"]
            print(
                f"body: {a.out}: {len(pts)} frames completed; model fit error initial {fe['initial']:.2f} mm, "
                f"refined {fe['refined']:.2f} mm; meshes in {a.out}/meshes, C3D {a.out}/trajectories.c3d"
            )
        elif a.body_command == "eval":
            from .evaluate import evaluate

            res = evaluate(
                a.truth,
                dict(m.split("=", 1) for m in a.models),
                frames=_frames(a.frames),
                min_cameras=a.min_cameras,
                hide_chest_mm=a.hide_chest_mm,
                quiet=a.quiet,
                options=_inpainter_options(a),
            )
            print(json.dumps(res, indent=1))
            if a.json:
                from .run import _atomic_json

                _atomic_json(a.json, res)
    except (RegistrationError, BodyError, ValueError, OSError) as e:
        print(f"suitcap body {a.body_command}: {e}", file=sys.stderr)
        return 2
    return 0


__all__ = ["HELP", "add_arguments", "run"]
