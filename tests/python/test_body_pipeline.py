"""The body pipeline on a seeded small studio sequence (issue 6): registration with the phenotype unknown,
refinement, hole filling, the files it writes, and its errors on bad input.

The sequence: the studio's ``tiny`` preset with all 16 cameras at 640x360 (cheap renders; visibility is decided by
the render's depth), 14 frames of calisthenics at 10 fps from 4.4 s (arms out near the A-pose, then arm
circles; 10 to train on, 4 held out), seed 4. The
observations are the truth corners seen by >= 2 cameras (``load_truth_points``); the truth adds breathing, muscle
and jiggle, has anny's 104-bone skeleton and weights and its own phenotype, none of which the fitter is given.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("suitcap._core")
from suitcap.body import register as reg_mod  # noqa: E402
from suitcap.body import run as body_run  # noqa: E402

# Bounds measured on this seeded sequence (docs/body.md "Measured"); never loosened.
ICP_RMS_MAX_MM = 6.0  # registration residual on the rest-like frame; measured 3.88
SLIP_MEDIAN_MAX_MM = 20.0  # registered vs true fabric point on the fitted body (torso, sleeves, legs); measured 11.3
REFINED_FIT_MAX_MM = 3.0  # model fit error on the held-out frames after refinement; measured 4.41 -> 1.80
HIDDEN_MEDIAN_MAX_MM = 6.0  # filled hidden corners vs truth (laplacian), median (measured 4.39)
HIDDEN_SOMETIMES_MEDIAN_MAX_MM = 1.5  # ... of the corners the held-out frames show in another frame (measured 0.53)

FRAMES = 14
TRAIN = set(range(0, 10))
TEST = set(range(10, FRAMES))


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    from suitcap.studio import studio

    out = tmp_path_factory.mktemp("bodyseq") / "cap"
    studio.generate(
        out,
        "tiny",
        4,
        {
            "frames": FRAMES,
            "fps": 10,
            "motion_start_s": 4.4,
            "keep_cameras": None,
            "crop": None,
            "width": 640,
            "height": 360,
            "focal_px": None,
        },
        progress=False,
    )
    return out


@pytest.fixture(scope="module")
def built(seq, tmp_path_factory):
    """init + refine on the training frames (the tests below read the files)."""
    out = tmp_path_factory.mktemp("body")
    train = reg_mod.load_truth_points(seq, frames=TRAIN)
    opt = reg_mod.RegisterOptions(extra_frames=4)
    _, init_rep = body_run.init_model(
        train, str(seq / "suit" / "topology.json"), str(out / "actor-initial.json"), quiet=True, options=opt
    )
    ref_rep = body_run.refine_model(
        str(out / "actor-initial.json"),
        train,
        str(out / "actor.json"),
        {"max_rounds": 30, "num_threads": 2},
        quiet=True,
    )
    return out, init_rep, ref_rep


def test_registration_with_unknown_phenotype(seq, built):
    from suitcap.studio import body as bodymod

    out, init_rep, _ = built
    r = init_rep["registration"]
    assert r["icp_rms_mm"] < ICP_RMS_MAX_MM, r
    assert r["icp_points"] > 900
    # the registered corners lie near their true fabric points (the suit's face/bary, never given to the fitter)
    suit = json.loads((seq / "suit.json").read_text())
    model = json.loads((out / "actor-initial.json").read_text())
    ph = model["provenance"]["phenotype"]
    tm = bodymod.template()
    v, _ = bodymod.rest_mesh(ph)
    n = suit["num_corners"]
    face = np.zeros(n, int)
    bary = np.zeros((n, 3))
    for c in suit["corners"]:
        face[c["id"]], bary[c["id"]] = c["face"], c["bary"]
    true_pt = np.einsum("nkc,nk->nc", v[tm.faces[face]], bary)
    rest = np.array(model["rest_vertices_mm"])[:n]  # the corners (added mesh vertices follow them)
    panel = np.array(json.loads((seq / "suit" / "topology.json").read_text())["corner_panel"])
    big = ~np.char.startswith(panel.astype(str), "sock")
    slip = np.linalg.norm(rest - true_pt, axis=1)[big]
    print(f"registration: ICP {r['icp_rms_mm']:.2f} mm, slip median {np.median(slip):.1f} mm")
    assert np.median(slip) < SLIP_MEDIAN_MAX_MM, np.median(slip)
    # the seams are closed: extra triangles exist and the rest mesh report says what stayed open
    assert len(model.get("triangles", [])) > 100
    # the pattern layout untangles the quads that registration folds (measured 46 -> 1) and the rest mesh closes:
    # one component, a sphere with three holes, open only at the neck and the two wrists (as from the true fabric)
    lay, rm = r["layout"], init_rep["rest_mesh"]
    print(f"layout: {lay}; rest mesh: {rm['components']} component(s), Euler {rm['euler']}")
    assert lay["bad_quads_before"] > 20 and lay["bad_quads_after"] <= 3, lay
    assert rm["components"] == 1 and rm["euler"] == -1, (rm["components"], rm["euler"])
    assert rm["non_manifold_edges"] == 0 and rm["non_manifold_vertices"] == 0
    assert len(rm["open_loops"]) == 3 and all(x["opening"] is not None for x in rm["open_loops"]), [
        (round(x["length_mm"]), x["opening"]) for x in rm["open_loops"]
    ]


def test_refinement_lowers_the_fit_error_on_held_out_frames(seq, built):
    out, _, ref = built
    test = reg_mod.load_truth_points(seq, frames=TEST)
    before = body_run.fit_error(str(out / "actor-initial.json"), test)["rms_mm"]
    after = body_run.fit_error(str(out / "actor.json"), test)["rms_mm"]
    print(f"held-out fit error: initial {before:.2f} -> refined {after:.2f} mm")
    assert after < before, (before, after)
    assert after < REFINED_FIT_MAX_MM, (before, after)
    rounds = [x["loss"] for x in ref["rounds"]]
    assert all(b <= a * (1 + 1e-9) for a, b in zip(rounds, rounds[1:], strict=False)), rounds


def test_fill_writes_meshes_c3d_and_meets_the_hidden_corner_bound(seq, built, tmp_path):
    import ezc3d

    out, _, _ = built
    test = reg_mod.load_truth_points(seq, frames=TEST)
    rep, xyz, state = body_run.fill(str(out / "actor.json"), test, str(tmp_path), "laplacian", quiet=True)
    assert np.isfinite(xyz).all() and set(np.unique(state)) <= {1, 2}
    faces0 = None
    for f in sorted(TEST):
        v, faces = body_run.read_ply_faces(str(tmp_path / "meshes" / f"{f:06d}.ply"))
        assert faces0 is None or faces == faces0  # the same topology every frame
        faces0 = faces
        k = test.frames.index(f)
        assert np.allclose(v, xyz[k], atol=1e-3)
    c3d = ezc3d.c3d(str(tmp_path / "trajectories.c3d"))
    res = c3d["data"]["meta_points"]["residuals"][0]  # (N, K): 0 observed, 1 filled
    assert np.array_equal(res.T == 0, state[:, : res.shape[0]] == 1)
    truth = np.array(
        [
            [c["xyz_mm"] for c in json.loads((seq / "truth" / "frames" / f"{f:06d}.json").read_text())["corners"]]
            for f in sorted(TEST)
        ]
    )
    n = truth.shape[1]
    hidden = state[:, :n] == 2
    err = np.linalg.norm(xyz[:, :n][hidden] - truth[hidden], axis=1)
    # corners the held-out frames show in another frame (what hole filling interpolates)
    sometimes = np.broadcast_to((state[:, :n] == 1).any(0), hidden.shape)[hidden]
    e_some = err[sometimes]
    print(
        f"hidden but seen in another frame: {len(e_some)}, median {np.median(e_some):.2f} mm, "
        f"p95 {np.percentile(e_some, 95):.2f} mm"
    )
    assert len(e_some) > 50
    assert np.median(e_some) < HIDDEN_SOMETIMES_MEDIAN_MAX_MM, np.median(e_some)
    print(f"hidden corners: {hidden.sum()}, median {np.median(err):.2f} mm, p95 {np.percentile(err, 95):.2f} mm")
    assert hidden.sum() > 100
    assert np.median(err) < HIDDEN_MEDIAN_MAX_MM, np.median(err)


def test_registration_skips_frames_it_cannot_fit(seq):
    """A frame whose pose the fit cannot reach from the rest-like frame's (here: turned 180 degrees about the
    vertical and moved 1 m) places no corners; the registration goes on without it."""
    pts = reg_mod.load_truth_points(seq, frames={0, 1})
    ids, xyz = list(pts.ids), list(pts.xyz)
    c = xyz[1].mean(0)
    turned = (xyz[1] - c) * np.array([-1.0, -1.0, 1.0]) + c + np.array([1000.0, 0.0, 0.0])
    # frame 1 shows corners frame 0 does not; keep frame 0 the rest-like one (more points)
    keep = np.isin(ids[1], ids[0]) | (np.arange(len(ids[1])) % 3 == 0)
    ids[1], xyz[1] = ids[1][keep], turned[keep]
    assert len(ids[1]) < len(ids[0]) and (~np.isin(ids[1], ids[0])).sum() >= 5
    r = reg_mod.register(
        reg_mod.SequencePoints(pts.frames, ids, xyz, "turned"),
        str(seq / "suit" / "topology.json"),
        reg_mod.RegisterOptions(icp_steps=40, extra_frames=2),
    )
    assert r.f_init == pts.frames[0]
    extra = r.report["extra_frames"]
    assert [e["frame"] for e in extra] == [pts.frames[1]] and extra[0]["skipped"], extra
    assert extra[0]["pose_rms_mm"] > reg_mod.RegisterOptions().max_extra_rms_mm
    assert not (r.source_frame == pts.frames[1]).any()


def test_bad_input_is_a_clear_error(seq, tmp_path):
    topo = str(seq / "suit" / "topology.json")
    pts = reg_mod.load_truth_points(seq, frames={0, 1})
    rng = np.random.default_rng(0)
    n = json.loads(Path(topo).read_text())["num_corners"]
    # labels scrambled: no frame's panels look like a body at rest
    bad = reg_mod.SequencePoints(pts.frames, [rng.permutation(n)[: len(i)] for i in pts.ids], pts.xyz, "scrambled")
    with pytest.raises(reg_mod.RegistrationError, match="no rest-like frame"):
        reg_mod.register(bad, topo)
    few = reg_mod.SequencePoints(pts.frames, [i[:120] for i in pts.ids], [x[:120] for x in pts.xyz], "few")
    with pytest.raises(reg_mod.RegistrationError, match="at least 200 needed"):
        reg_mod.register(few, topo)
    # 50 mm of noise on every point: the panels still look like a body at rest, but no anny fits them
    noisy = reg_mod.SequencePoints(pts.frames, pts.ids, [x + rng.normal(0, 50, x.shape) for x in pts.xyz], "noisy")
    with pytest.raises(reg_mod.RegistrationError, match="registration failed: the fit of anny to the rest-like"):
        reg_mod.register(noisy, topo, reg_mod.RegisterOptions(icp_steps=30))
    wrong = reg_mod.SequencePoints(pts.frames, [i + n for i in pts.ids], pts.xyz, "other-suit")
    with pytest.raises(reg_mod.RegistrationError, match="does not match"):
        reg_mod.register(wrong, topo)
    # a topology whose corner_grid does not give [i, j] for every corner
    doc = json.loads(Path(topo).read_text())
    doc["corner_grid"] = doc["corner_grid"][:-1]
    with pytest.raises(reg_mod.RegistrationError, match="corner_grid: expected"):
        reg_mod.register(pts, doc)
    # the CLI: a missing frames folder → exit 2 with the path
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "suitcap.cli",
            "body",
            "init",
            "--run",
            str(tmp_path / "nope"),
            "--topology",
            topo,
            "--out",
            str(tmp_path / "a.json"),
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 2 and "no frames folder" in r.stderr, r.stderr
    assert not (tmp_path / "a.json").exists()


def test_run_points_come_from_the_temporal_results_where_every_frame_has_one(tmp_path):
    """A run with ``temporal/`` (the temporal label propagation) gives the body stage those points; a run whose
    ``temporal/`` lacks a frame (an interrupted run) gives the frame results."""

    def frame_file(path, f, ids):
        path.parent.mkdir(parents=True, exist_ok=True)
        pts = [{"id": i, "xyz_mm": [float(i), 0.0, 0.0]} for i in ids]
        path.write_text(json.dumps({"frame": f, "points": pts}))

    run = tmp_path / "run"
    for f in (0, 1):
        frame_file(run / "frames" / f"{f:06d}.json", f, [1, 2])
    frame_file(run / "temporal" / "000000.json", 0, [1, 2, 3])
    pts = reg_mod.load_run_points(run)
    assert [len(i) for i in pts.ids] == [2, 2]
    frame_file(run / "temporal" / "000001.json", 1, [1, 2, 3, 4])
    pts = reg_mod.load_run_points(run)
    assert pts.frames == [0, 1] and [len(i) for i in pts.ids] == [3, 4]
