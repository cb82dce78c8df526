"""Speed of the body stage (issue 6 targets): ``python -m suitcap.body.bench --truth CAP --model actor.json``.

* refinement on a ``--frames``-frame training sequence (default 1000: the capture's truth points, cycled through its
  frames when it has fewer — the cost depends on the point count per frame, not on the poses), ``--rounds``
  alternations, seconds per round and in all;
* hole filling of one 150-frame window (the ``laplacian`` inpainter, all included: pose fits, unposing, the solve,
  skinning) vs the ``lbs`` inpainter on the same frames, side by side in one run;
* the window's sparse solve alone (eq. 8–10 on the inverse-skinned displacements: what the paper times at ~10 s),
  with its unknowns, PCG iterations and seconds.

Prints one line per figure and writes ``--json``.
"""

from __future__ import annotations

import argparse
import json
import os
import time

from .register import SequencePoints, load_truth_points
from .run import _atomic_json, fill, refine_model


def _cycled(seq: SequencePoints, n: int) -> SequencePoints:
    k = len(seq)
    idx = [i % k for i in range(n)]
    return SequencePoints(list(range(n)), [seq.ids[i] for i in idx], [seq.xyz[i] for i in idx], seq.source)


def _corners_only(model_path: str, out_path: str) -> str:
    """The model without the vertices added to close its rest mesh (and the triangles over them)."""
    import numpy as np

    from .model import read_model, write_model

    m = read_model(model_path)
    c = int(m.provenance.get("corner_vertices", m.num_vertices))
    m.rest, m.weights = m.rest[:c], m.weights[:c]
    if m.mode_mean is not None:
        m.mode_mean, m.modes = m.mode_mean[:c], m.modes[:, :c]
    tri = np.asarray(m.triangles, dtype=np.int64).reshape(-1, 3)
    m.triangles = tri[tri.max(axis=1) < c] if len(tri) else tri
    m.provenance = dict(m.provenance, corner_vertices=c)
    write_model(out_path, m)
    return out_path


def _solve_alone(model_path: str, win: SequencePoints, threads: int) -> dict:
    """The hole-filling solve of one window on its own: poses fitted, observations unposed (as the inpainter does,
    observations displaced > 80 mm dropped), then ``_core.body_hole_fill`` timed."""
    from suitcap import _core

    from .model import read_model
    from .modes import observed_displacements

    with open(model_path, encoding="utf-8") as f:
        text = f.read()
    disp, obs, _ = observed_displacements(read_model(model_path), text, win, threads)
    t = time.time()
    _, rep = _core.body_hole_fill(text, disp, obs, {"threads": threads})
    return {
        "solve_s": time.time() - t,
        "solve_unknowns": int(rep["unknowns"]),
        "solve_pcg_iterations": int(rep["pcg_max_iterations"]),
        "solve_report": rep,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m suitcap.body.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--truth", required=True, help="a studio capture (truth points seen by >= 2 cameras)")
    ap.add_argument("--model", required=True, help="an actor model (initial or refined)")
    ap.add_argument("--frames", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=10)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--window", type=int, default=150)
    ap.add_argument("--out", default="build/bench/body")
    ap.add_argument("--json")
    ap.add_argument(
        "--corners-only",
        action="store_true",
        help="time the model cut down to the suit's corners and quads (no vertices or triangles added to close "
        "the rest mesh): the paper's mesh",
    )
    a = ap.parse_args(argv)
    seq = load_truth_points(a.truth)
    res = {"capture": os.path.abspath(a.truth), "model": os.path.abspath(a.model), "threads": a.threads}
    os.makedirs(a.out, exist_ok=True)
    if a.corners_only:
        a.model = _corners_only(a.model, os.path.join(a.out, "actor-corners-only.json"))
        res["model_corners_only"] = a.model

    win = _cycled(seq, a.window)
    for inp in ("lbs", "laplacian"):
        t = time.time()
        rep, _, _ = fill(a.model, win, a.out, inp, quiet=True, write_meshes=False, options={"threads": a.threads})
        res[f"fill_{inp}_s"] = time.time() - t
        res[f"fill_{inp}_inpaint_s"] = rep["inpaint_seconds"]
        print(
            f"bench: {inp} inpainter, one {a.window}-frame window of {rep['vertices']} vertices "
            f"({rep['filled']} filled corner samples): {rep['inpaint_seconds']:.2f} s",
            flush=True,
        )
    res["fill_laplacian_over_lbs"] = res["fill_laplacian_inpaint_s"] / max(res["fill_lbs_inpaint_s"], 1e-9)
    print(f"bench: laplacian / lbs = {res['fill_laplacian_over_lbs']:.2f}", flush=True)
    res.update(_solve_alone(a.model, win, a.threads))
    print(
        f"bench: the window's solve alone: {res['solve_unknowns']} unknowns per coordinate, "
        f"{res['solve_pcg_iterations']} PCG iterations, {res['solve_s']:.2f} s",
        flush=True,
    )

    train = _cycled(seq, a.frames)
    t = time.time()
    rep = refine_model(
        a.model,
        train,
        os.path.join(a.out, "actor-bench.json"),
        {"max_rounds": a.rounds, "num_threads": a.threads, "min_relative_decrease": 0.0},
        quiet=True,
        modes=0,
    )
    s = time.time() - t
    rounds = len(rep.get("rounds", []))
    res.update(
        {
            "refine_frames": a.frames,
            "refine_points": int(train.counts().sum()),
            "refine_rounds": rounds,
            "refine_s": s,
            "refine_s_per_round": s / max(1, rounds),
        }
    )
    print(
        f"bench: refinement, {a.frames} frames ({res['refine_points']} points), {rounds} rounds: {s:.1f} s "
        f"({res['refine_s_per_round']:.2f} s per round; 50 rounds ≈ {50 * res['refine_s_per_round'] / 60:.1f} min)",
        flush=True,
    )
    if a.json:
        _atomic_json(a.json, res)
    else:
        print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
