"""Human annotations (suitcap.cnn.annotations, docs/annotation-format.md): the format's round trip,
one test per validation error, the authors' layout import (vertex order, y axis, offset), the
studio truth export checked against suit.json and against data.load_capture, and the CLI."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from suitcap.cnn import annotations as A
from suitcap.cnn import data
from suitcap.eval import eval_image

W, H = 64, 48
PY = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "python")

# Two white squares of a checkerboard, clockwise (y down) from the top-left.
GOOD = {
    "format": "suitcap.annotation",
    "version": 1,
    "image": "img.png",
    "width": W,
    "height": H,
    "corners": [
        {"xy": [10.0, 10.0], "id": None, "state": "visible"},
        {"xy": [30.0, 10.5], "id": 7, "state": "visible"},
        {"xy": [30.0, 30.0], "id": None, "state": "ambiguous"},
        {"xy": [10.0, 30.0], "id": None, "state": "visible"},
        {"xy": [50.0, 30.0], "id": None, "state": "visible"},
        {"xy": [50.0, 47.0], "id": None, "state": "visible"},
        {"xy": [30.0, 47.0], "id": None, "state": "visible"},
    ],
    "quads": [{"corners": [0, 1, 2, 3], "code": "2L"}, {"corners": [2, 4, 5, 6], "code": "AY"}],
    "ignore": [[55.25, 5.0]],
    "annotator": "test",
    "notes": "hand-made",
}


@pytest.fixture
def folder(tmp_path):
    cv2.imwrite(str(tmp_path / "img.png"), np.full((H, W), 128, np.uint8))
    return tmp_path


def _put(folder: Path, d: dict, name="a.json") -> Path:
    p = folder / name
    p.write_text(json.dumps(d))
    return p


def test_round_trip_read_write(folder):
    a = A.read(_put(folder, GOOD))
    assert a.image_path == folder / "img.png" and (a.width, a.height) == (W, H)
    np.testing.assert_array_equal(a.corners[1], [30.0, 10.5])
    assert a.ids.tolist() == [-1, 7, -1, -1, -1, -1, -1] and a.ids.dtype == np.int64
    assert a.ambiguous.tolist() == [False, False, True, False, False, False, False]
    assert a.state[2] == "ambiguous" and a.quads.shape == (2, 4) and a.codes == ["2L", "AY"]
    assert a.ignore.shape == (1, 2) and a.annotator == "test" and a.path == folder / "a.json"
    # written elsewhere: the image path becomes relative to the new file, values are exact
    out = folder / "sub" / "b.json"
    A.write(a, out)
    assert json.loads(out.read_text())["image"] == "../img.png"
    b = A.read(out)
    for f in ("corners", "ids", "ambiguous", "quads", "ignore"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert (b.image_path, b.codes, b.notes, b.annotator) == (a.image_path, a.codes, a.notes, a.annotator)
    A.write(b, folder / "sub" / "c.json")
    assert (folder / "sub" / "c.json").read_bytes() == out.read_bytes()
    assert sorted(p.name for p in (folder / "sub").iterdir()) == ["b.json", "c.json"]  # no temp files left


def test_write_refuses_an_invalid_annotation_and_keeps_the_old_file(folder):
    a = A.read(_put(folder, GOOD))
    A.write(a, folder / "out.json")
    before = (folder / "out.json").read_bytes()
    a.quads[0] = [0, 3, 2, 1]  # counter-clockwise
    with pytest.raises(A.AnnotationError, match=r"out\.json: quads\[0\]: .*counter-clockwise"):
        A.write(a, folder / "out.json")
    assert (folder / "out.json").read_bytes() == before


def _set(path, value):
    def f(d):
        o = d
        for k in path[:-1]:
            o = o[k]
        o[path[-1]] = value

    return f


def _delete(path):
    def f(d):
        o = d
        for k in path[:-1]:
            o = o[k]
        del o[path[-1]]

    return f


CASES = {
    "missing width": (_delete(["width"]), "a.json: width: missing"),
    "missing corners": (_delete(["corners"]), "a.json: corners: missing"),
    "missing xy": (_delete(["corners", 3, "xy"]), r"corners\[3\]\.xy: missing"),
    "missing quad code": (_delete(["quads", 1, "code"]), r"quads\[1\]\.code: missing"),
    "ill-typed width": (_set(["width"], "64"), "width: expected a positive integer"),
    "bool height": (_set(["height"], True), "height: expected a positive integer"),
    "wrong format": (_set(["format"], "labelme"), 'format: expected "suitcap.annotation"'),
    "wrong version": (_set(["version"], 2), "version: expected 1"),
    "ill-typed image": (_set(["image"], 5), "image: expected a path"),
    "ill-typed corners": (_set(["corners"], {"xy": [1, 2]}), "corners: expected a list"),
    "ill-typed xy": (_set(["corners", 2, "xy"], "10,20"), r"corners\[2\]\.xy: expected \[x, y\]"),
    "three coordinates": (_set(["corners", 2, "xy"], [1, 2, 3]), r"corners\[2\]\.xy: expected \[x, y\]"),
    "nan coordinate": (_set(["corners", 1, "xy"], [float("nan"), 3.0]), r"corners\[1\]\.xy: .*finite"),
    "inf coordinate": (_set(["corners", 1, "xy"], [3.0, float("inf")]), r"corners\[1\]\.xy: .*finite"),
    "x beyond the image": (_set(["corners", 4, "xy"], [W + 0.01, 30.0]), r"corners\[4\]\.xy: .*outside the 64x48"),
    "y above the image": (_set(["corners", 0, "xy"], [10.0, -1.01]), r"corners\[0\]\.xy: .*outside"),
    "ignore outside": (_set(["ignore", 0], [70.0, 5.0]), r"ignore\[0\]: .*outside"),
    "ignore nan": (_set(["ignore", 0], [float("nan"), 5.0]), r"ignore\[0\]: .*finite"),
    "negative id": (_set(["corners", 0, "id"], -1), r"corners\[0\]\.id: expected a suit corner id"),
    "duplicate id": (_set(["corners", 3, "id"], 7), r"corners\[3\]\.id: id 7 is also corners\[1\]"),
    "bad state": (_set(["corners", 0, "state"], "hidden"), r'corners\[0\]\.state: expected "visible" or "ambiguous"'),
    "unknown field": (_set(["quad"], []), "a.json: quad: unknown field"),
    "index out of range": (
        _set(["quads", 1, "corners"], [2, 4, 57, 6]),
        r"a\.json: quads\[1\]\.corners\[2\]: index 57 out of range \(7 corners\)",
    ),
    "ill-typed index": (_set(["quads", 0, "corners"], [0, 1, 2.0, 3]), r"corners\[2\]: expected an integer"),
    "three corners": (_set(["quads", 0, "corners"], [0, 1, 2]), r"quads\[0\]\.corners: expected 4 corner indices"),
    "duplicate index": (_set(["quads", 0, "corners"], [0, 1, 2, 1]), r"quads\[0\]\.corners: corner index 1 appears"),
    "not convex": (_set(["corners", 2, "xy"], [15.0, 15.0]), r"quads\[0\]: corners \[0, 1, 2, 3\]: not convex"),
    "self-intersecting": (_set(["quads", 0, "corners"], [0, 1, 3, 2]), r"quads\[0\]: .*not convex"),
    "counter-clockwise": (_set(["quads", 0, "corners"], [0, 3, 2, 1]), r"quads\[0\]: .*counter-clockwise"),
    "degenerate": (_set(["corners", 2, "xy"], [30.0, 10.5]), r"quads\[0\]: .*degenerate"),
    "code of three": (_set(["quads", 0, "code"], "2LX"), r"quads\[0\]\.code: expected a code of exactly two"),
    "code of one": (_set(["quads", 0, "code"], "2"), r"quads\[0\]\.code: expected a code of exactly two"),
    "code not a string": (_set(["quads", 0, "code"], 21), r"quads\[0\]\.code: expected a code of exactly two"),
    "outside the alphabet": (_set(["quads", 1, "code"], "A0"), r"quads\[1\]\.code: .*'0' is not in the suit alphabet"),
    "lower case": (_set(["quads", 1, "code"], "ay"), r"quads\[1\]\.code: .*'a' is not in the suit alphabet"),
    "duplicate code": (_set(["quads", 1, "code"], "2L"), r"quads\[1\]\.code: code '2L' is also quads\[0\]"),
    "image size mismatch": (_set(["width"], 65), r"width/height: 65x48, but the image file .*img\.png is 64x48"),
    "missing image": (_set(["image"], "nope.png"), r"a\.json: image: image file .*nope\.png does not exist"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_validation_error(folder, case):
    mutate, fragment = CASES[case]
    d = copy.deepcopy(GOOD)
    mutate(d)
    p = _put(folder, d)
    with pytest.raises(A.AnnotationError, match=fragment) as e:
        A.read(p)
    assert str(e.value).startswith(str(p) + ": ")


def test_edges_allow_half_a_pixel_beyond_the_image(folder):
    d = copy.deepcopy(GOOD)
    d["ignore"] = [[-1.0, -1.0], [W + 0.0, H + 0.0]]  # image edges at -0.5 and W - 0.5, +0.5 px
    assert len(A.read(_put(folder, d)).ignore) == 2


def test_unreadable_image_and_bad_json(folder):
    (folder / "broken.png").write_bytes(b"not a png")
    d = dict(GOOD, image="broken.png")
    with pytest.raises(A.AnnotationError, match=r"a\.json: image: cannot read the image file .*broken\.png"):
        A.read(_put(folder, d))
    (folder / "b.json").write_text('{"format": ')
    with pytest.raises(A.AnnotationError, match=r"b\.json: not valid JSON"):
        A.read(folder / "b.json")
    with pytest.raises(A.AnnotationError, match=r"c\.json: cannot read"):
        A.read(folder / "c.json")
    # without the image check, a missing image is fine
    assert A.read(_put(folder, dict(GOOD, image="nope.png")), check_image=False).width == W


def _suit(folder, alphabet="2LAY"):
    s = {
        "format": "suitcap.suit",
        "version": 1,
        "alphabet": alphabet,
        "num_corners": 10,
        "codes": [{"code": "2L", "corners": [3, 7, 8, 9]}, {"code": "AY", "corners": [0, 1, 2, 4]}],
    }
    (folder / "suit.json").write_text(json.dumps(s))
    return folder / "suit.json"


def test_suit_checks(folder):
    _suit(folder)
    ok = dict(copy.deepcopy(GOOD), suit="suit.json")
    assert A.read(_put(folder, ok)).suit_path == folder / "suit.json"
    cases = [
        (_set(["quads", 1, "code"], "LY"), r"quads\[1\]\.code: code 'LY' is not in the suit"),
        (_set(["quads", 1, "code"], "A7"), r"quads\[1\]\.code: .*'7' is not in the suit alphabet '2LAY'"),
        (_set(["corners", 0, "id"], 10), r"corners\[0\]\.id: id 10 out of range \(10 corners"),
        (_set(["suit"], "missing.json"), r"a\.json: suit: suit file .*missing\.json does not exist"),
    ]
    for mutate, fragment in cases:
        d = copy.deepcopy(ok)
        mutate(d)
        with pytest.raises(A.AnnotationError, match=fragment):
            A.read(_put(folder, d))
    d = copy.deepcopy(ok)
    for k, i in enumerate([3, 7, 9, 8]):  # all four ids known, but not code 2L's corners in its order
        d["corners"][k]["id"] = i
    with pytest.raises(A.AnnotationError, match=r"quads\[0\]: corner ids \[3, 7, 9, 8\] do not match code '2L'"):
        A.read(_put(folder, d))
    for k, i in enumerate([3, 7, 8, 9]):
        d["corners"][k]["id"] = i
    assert A.read(_put(folder, d)).ids[:4].tolist() == [3, 7, 8, 9]
    # an alphabet given to read (no suit): the default is the suits' alphabet, None allows anything
    d = dict(copy.deepcopy(GOOD), quads=[{"corners": [0, 1, 2, 3], "code": "2O"}])
    with pytest.raises(A.AnnotationError, match="'O' is not in the suit alphabet"):
        A.read(_put(folder, d))
    assert A.read(_put(folder, d), alphabet=None).codes == ["2O"]


# ----------------------------------------------------------------------------- the authors' layout

# a 3 x 2 grid of vertices, two quads clockwise (y down) from their first vertex, the third
# counter-clockwise (its first vertex, the code's top-left, must stay first), a lower-case code
VERTS = [[8.0, 8.0], [28.0, 8.0], [48.0, 8.0], [8.0, 28.0], [28.0, 28.0], [48.0, 28.0], [28.0, 44.0]]
LAYOUT = {
    "verts": VERTS,
    "indices": [[0, 1, 4, 3], [4, 1, 2, 5], [3, 4, 6, 0]],
    "codes": ["2L", "ay", "K7"],
}


def test_layout_import_auto_reverses_counter_clockwise_quads(folder):
    # quad 2 = 3 -> 4 -> 6 -> 0 is not convex; use a valid counter-clockwise one instead
    lay = copy.deepcopy(LAYOUT)
    lay["verts"].append([8.0, 44.0])  # 7
    lay["indices"][2] = [3, 7, 6, 4]  # (8,28) (8,44) (28,44) (28,28): counter-clockwise with y down
    (folder / "L.json").write_text(json.dumps(lay))
    rep = {}
    a = A.from_layout(folder / "L.json", folder / "img.png", report=rep)
    assert rep["reversed"] == [2] and rep["codes_uppercased"] == 1
    assert a.quads.tolist() == [[0, 1, 4, 3], [4, 1, 2, 5], [3, 4, 6, 7]]
    assert a.codes == ["2L", "AY", "K7"] and (a.width, a.height) == (W, H)
    assert (a.ids == -1).all() and not a.ambiguous.any() and len(a.corners) == 8
    assert "1 of 3 quads were counter-clockwise" in a.notes
    np.testing.assert_array_equal(a.corners, lay["verts"])
    A.write(a, folder / "a.json")
    assert A.read(folder / "a.json").quads.tolist() == a.quads.tolist()
    # order="clockwise" refuses it, naming the layout field
    with pytest.raises(A.AnnotationError, match=r"L\.json: indices\[2\]: .*counter-clockwise.*order='clockwise'"):
        A.from_layout(folder / "L.json", folder / "img.png", order="clockwise")


def test_layout_import_counterclockwise_order(folder):
    lay = copy.deepcopy(LAYOUT)
    lay["indices"] = [[q[0], q[3], q[2], q[1]] for q in lay["indices"][:2]]
    lay["codes"] = lay["codes"][:2]
    (folder / "L.json").write_text(json.dumps(lay))
    for order in ("auto", "counterclockwise"):
        rep = {}
        a = A.from_layout(folder / "L.json", folder / "img.png", order=order, report=rep)
        assert a.quads.tolist() == [[0, 1, 4, 3], [4, 1, 2, 5]] and rep["reversed"] == [0, 1]
    with pytest.raises(A.AnnotationError, match=r"indices\[0\]: .*counter-clockwise"):
        A.from_layout(folder / "L.json", folder / "img.png", order="clockwise")
    lay["indices"][1] = [4, 1, 2, 5]  # clockwise in a layout declared counter-clockwise
    (folder / "L.json").write_text(json.dumps(lay))
    with pytest.raises(A.AnnotationError, match=r"indices\[1\]: .* run clockwise .*order='counterclockwise'"):
        A.from_layout(folder / "L.json", folder / "img.png", order="counterclockwise")


def test_layout_import_y_up_and_offset(folder):
    lay = copy.deepcopy(LAYOUT)
    lay["indices"], lay["codes"] = lay["indices"][:2], lay["codes"][:2]
    # the same layout with y pointing up and the pixel-corner origin (top-left pixel centre at 0.5)
    up = dict(lay, verts=[[x + 0.5, (H - 1 - y) + 0.5] for x, y in VERTS])
    (folder / "up.json").write_text(json.dumps(up))
    rep = {}
    a = A.from_layout(folder / "up.json", folder / "img.png", y_up=True, offset=-0.5, report=rep)
    np.testing.assert_allclose(a.corners, VERTS, atol=1e-12)
    assert a.quads.tolist() == lay["indices"] and rep["reversed"] == [] and rep["y_up"]
    # read as y down, the same file's quads are all counter-clockwise: auto reverses them
    b = A.from_layout(folder / "up.json", folder / "img.png", offset=-0.5, report=rep)
    assert rep["reversed"] == [0, 1] and b.quads.tolist() == [[0, 3, 4, 1], [4, 5, 2, 1]]
    # to_layout with the same options gives the file back
    back = A.to_layout(a, y_up=True, offset=-0.5)
    np.testing.assert_allclose(back["verts"], up["verts"], atol=1e-12)
    assert back["indices"] == lay["indices"] and back["codes"] == ["2L", "AY"]


@pytest.mark.parametrize(
    "mutate, fragment",
    [
        (_set(["indices", 1], [4, 1, 2, 57]), r"L\.json: indices\[1\]: vertex index 57 out of range \(7 verts\)"),
        (_set(["indices", 1], [4, 1, 2]), r"indices\[1\]: expected 4 vertex indices"),
        (_set(["indices", 1], [4, 1, 2, 4]), r"indices\[1\]: a vertex appears more than once"),
        (_set(["indices", 0], [0, 1, 3, 4]), r"indices\[0\]: vertices \[0, 1, 3, 4\]: not convex"),
        (_set(["codes", 1], "A"), r"codes\[1\]: expected a code of exactly two"),
        (_set(["codes", 1], "A0"), r"codes\[1\]: .*'0' is not in the suit alphabet"),
        (_set(["codes", 1], "2l"), r"codes\[1\]: code '2L' is also codes\[0\]"),
        (_set(["codes"], ["2L"]), r"codes: 1 codes for 2 quads"),
        (_set(["verts", 3], [8.0, float("nan")]), r"verts\[3\]: .*finite"),
        (_set(["verts", 2], [70.0, 8.0]), r"verts\[2\]: \[70, 8\] \(after offset 0\) lies outside the 64x48 image"),
        (_delete(["indices"]), r"L\.json: indices: missing"),
    ],
)
def test_layout_errors_name_the_layout_field(folder, mutate, fragment):
    lay = copy.deepcopy(LAYOUT)
    lay["indices"], lay["codes"] = lay["indices"][:2], lay["codes"][:2]
    mutate(lay)
    (folder / "L.json").write_text(json.dumps(lay))
    with pytest.raises(A.AnnotationError, match=fragment):
        A.from_layout(folder / "L.json", folder / "img.png")


def test_layout_needs_the_image(folder):
    (folder / "L.json").write_text(json.dumps(LAYOUT))
    with pytest.raises(A.AnnotationError, match=r"image \(given\): image file .*none\.png does not exist"):
        A.from_layout(folder / "L.json", folder / "none.png")


# ----------------------------------------------------------------------------- the studio's truth


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A tiny studio capture, 1 camera x 1 frame (as test_studio.py's fixture, ~10 s)."""
    from suitcap.studio import studio

    out = tmp_path_factory.mktemp("annotations") / "tiny-5"
    studio.generate(out, "tiny", seed=5, overrides={"frames": 1, "keep_cameras": 1}, progress=False)
    return out


@pytest.fixture(scope="module")
def exported(tiny, tmp_path_factory):
    out = tmp_path_factory.mktemp("annotations") / "ann"
    files = A.export_studio(tiny, out)
    return out, files


def test_from_studio_quads_read_through_the_suit_give_their_code(tiny):
    cap = json.loads((tiny / "capture.json").read_text())
    cam, frame = cap["cameras"][0], cap["frames"][0]
    a = A.from_studio(tiny, cam, frame)
    truth = json.loads((tiny / "truth" / "images" / cam / f"{frame:06d}.json").read_text())
    suit = json.loads((tiny / "suit.json").read_text())
    by_corners = {tuple(c["corners"]): c["code"] for c in suit["codes"]}
    states = [c["state"] for c in truth["corners"]]
    assert len(a.corners) == states.count("visible") + states.count("ambiguous") > 50
    assert int(a.ambiguous.sum()) == states.count("ambiguous")
    assert len(a.quads) == sum(s["state"] == "visible" for s in truth["squares"]) > 10
    for q, code in zip(a.quads, a.codes, strict=True):
        assert by_corners[tuple(int(i) for i in a.ids[q])] == code
        assert not a.ambiguous[q].any()  # visible squares have four visible corners
    np.testing.assert_array_equal(a.ignore, np.array(truth["ignore_xy"]).reshape(-1, 2))
    assert a.suit_path == tiny / "suit.json" and a.image_path.is_file()
    A.validate(a, check_image=True)  # ids, codes and orders agree with suit.json


def test_export_read_and_load_give_load_captures_targets(tiny, exported):
    out, files = exported
    cap = json.loads((tiny / "capture.json").read_text())
    assert [f.relative_to(out).as_posix() for f in files] == [
        f"{c}/{f:06d}.json" for c in cap["cameras"] for f in cap["frames"]
    ]
    d = json.loads(files[0].read_text())
    assert not os.path.isabs(d["image"]) and not os.path.isabs(d["suit"])
    assert (files[0].parent / d["image"]).resolve() == (tiny / "images" / cap["cameras"][0] / "000000.png").resolve()
    a = A.read(files[0])  # the image and the suit checks pass
    assert a.origin["camera"] == cap["cameras"][0]
    ours = A.load_annotated_images([out])
    theirs = data.load_capture(tiny)
    assert len(ours) == len(theirs) == len(files)
    for s, t in zip(ours, theirs, strict=True):
        assert (s.capture, s.camera, s.frame) == (t.capture, t.camera, t.frame)
        np.testing.assert_array_equal(s.image, t.image)
        np.testing.assert_array_equal(s.pos, t.pos)  # visible corners + ignore_xy, same order
        # ours: the ambiguous corners; load_capture adds hidden border corners and unlabelled X-junctions
        assert 0 < len(s.ign) <= len(t.ign)
        assert (np.linalg.norm(s.ign[:, None] - t.ign[None], axis=2).min(1) == 0).all()
        # the scorer sees the same truth: identical corner, label and quad metrics for one run
        rng = np.random.default_rng(0)
        tr = t.truth
        vis = [c for c in tr["corners"] if c["state"] != "hidden"]
        det = [[*(np.array(c["xy"]) + rng.normal(0, 0.3, 2)).tolist(), 1.0] for c in vis]
        det += rng.uniform(0, 400, (30, 2)).tolist() + [[*p, 1.0] for p in tr["ignore_xy"][:5]]
        k_of = {c["id"]: k for k, c in enumerate(vis)}
        quads = [
            {"code": q["code"], "corners": [k_of[i] for i in q["corners"]], "confidence": 1.0}
            for q in tr["squares"]
            if q["state"] == "visible"
        ]
        run = {"corners": det, "quads": quads, "labels": [[k, c["id"]] for k, c in enumerate(vis)]}
        r0, r1 = eval_image(tr, run), eval_image(s.truth, run)
        for key in ("tp", "fn", "fp", "ignored", "ignored_ambiguous", "labels_correct", "labels_wrong"):
            assert r0[key] == r1[key], key
        assert r0["quads_correct"] == r1["quads_correct"] == len(quads) > 0
    with_xj = A.load_annotated_images(files, find_unlabelled=True)
    assert len(with_xj[0].ign) >= len(ours[0].ign)


def test_export_refuses_a_used_folder_unless_forced(tiny, tmp_path):
    out = tmp_path / "ann"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="not empty"):
        A.export_studio(tiny, out)
    files = A.export_studio(tiny, out, force=True)
    assert (out / "keep.txt").read_text() == "mine" and all(f.is_file() for f in files)
    assert [p.name for p in tmp_path.iterdir()] == ["ann"]  # no temporary folder left


def test_truth_ids_number_unknown_corners_past_the_known_ones(folder):
    a = A.read(_put(folder, GOOD))
    ids = A.truth_ids(a)
    assert ids.tolist() == [8, 7, 10, 11, 12, 13, 14] and len(set(ids.tolist())) == len(ids)
    a.ids[:] = -1
    assert A.truth_ids(a).tolist() == list(range(7))
    pos, ign = A.corner_targets(a)
    assert len(pos) == 6 + 1 and ign.tolist() == [[30.0, 30.0]]
    t = A.to_truth(a)
    assert t["squares"][0]["corners"] == [0, 1, 2, 3] and t["corners"][2]["state"] == "ambiguous"
    assert eval_image(t, {"corners": [[10.2, 10.1], [30.0, 30.0], [55.0, 5.0]]})["tp"] == 1


# ----------------------------------------------------------------------------- command line


def _cli(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=os.path.abspath(PY) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run(
        [sys.executable, "-m", "suitcap.cnn.annotations", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=120,
    )


def test_cli_check_good_and_bad(folder):
    good = _put(folder, GOOD, "good.json")
    bad = copy.deepcopy(GOOD)
    bad["quads"][1]["corners"] = [2, 4, 57, 6]
    bad = _put(folder, bad, "bad.json")
    r = _cli("check", good)
    assert r.returncode == 0, r.stderr
    assert "good.json: 7 corners (6 visible, 1 ambiguous, 1 with ids), 2 quads, 1 ignore points" in r.stdout
    r = _cli("check", good, bad)
    assert r.returncode == 1
    assert "bad.json: quads[1].corners[2]: index 57 out of range (7 corners)" in r.stderr
    assert "1 of 2 files are invalid" in r.stderr and "good.json: 7 corners" in r.stdout


def test_cli_import_layout_and_to_layout(folder):
    (folder / "L.json").write_text(json.dumps(dict(LAYOUT, indices=LAYOUT["indices"][:2], codes=LAYOUT["codes"][:2])))
    r = _cli("import-layout", "--layout", folder / "L.json", "--image", folder / "img.png", "--out", folder / "a.json")
    assert r.returncode == 0, r.stderr
    assert "reversed 0 counter-clockwise quads; 1 codes upper-cased" in r.stdout
    assert A.read(folder / "a.json").codes == ["2L", "AY"]
    r = _cli("to-layout", folder / "a.json", "--out", folder / "L2.json")
    assert r.returncode == 0, r.stderr
    back = json.loads((folder / "L2.json").read_text())
    assert back["verts"] == VERTS and back["indices"] == LAYOUT["indices"][:2] and back["codes"] == ["2L", "AY"]
    # a bad layout: error on stderr, non-zero status, no output file
    (folder / "bad.json").write_text(json.dumps(dict(LAYOUT, codes=["2L", "AY", "K0"])))
    img = folder / "img.png"
    r = _cli("import-layout", "--layout", folder / "bad.json", "--image", img, "--out", folder / "b.json")
    assert r.returncode == 1 and "bad.json: codes[2]:" in r.stderr and not (folder / "b.json").exists()


def test_cli_export_studio(tiny, tmp_path):
    r = _cli("export-studio", "--capture", tiny, "--out", tmp_path / "ann")
    assert r.returncode == 0, r.stderr
    assert "1 annotations" in r.stdout
    r = _cli("check", tmp_path / "ann")
    assert r.returncode == 0 and "quads" in r.stdout, r.stderr
    r = _cli("export-studio", "--capture", tmp_path / "nothing", "--out", tmp_path / "ann2")
    assert r.returncode == 1 and "capture.json" in r.stderr and not (tmp_path / "ann2").exists()
