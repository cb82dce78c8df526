"""labelbench's list of wrong ids: each is traced to the stage that first gave it."""

from suitcap.cnn import labelbench


def _w(camera, frame, det, cid, kind="wrong_id"):
    return {"camera": camera, "frame": frame, "corner_index": det, "claimed_id": cid, "kind": kind}


def test_wrong_ids_are_traced_to_the_stage_that_gave_them():
    image = [_w("c0", 0, 1, 10), _w("c0", 0, 2, 11), _w("c1", 0, 5, 12, "truth_hidden")]
    multiview = [_w("c0", 0, 1, 10), _w("c1", 1, 3, 13)]  # the check dropped (c0, 0, 2, 11)
    temporal = [_w("c0", 0, 1, 10), _w("c1", 1, 3, 13), _w("c2", 1, 4, 14), _w("c1", 0, 5, 12, "truth_hidden")]
    rec = {
        "labels": {"wrong_list": image},
        "labels_multiview": {"wrong_list": multiview},
        "labels_temporal": {"wrong_list": temporal, "wrong_ids": [w for w in temporal if w["kind"] == "wrong_id"]},
    }
    got = [(w["claimed_id"], w["from"]) for w in labelbench.wrong_id_origins(rec)]
    assert got == [(10, "image"), (13, "multiview"), (14, "temporal")]
    # without the temporal stage the check's list is the last one
    rec["labels_temporal"] = None
    got = [(w["claimed_id"], w["from"]) for w in labelbench.wrong_id_origins(rec)]
    assert got == [(10, "image"), (13, "multiview")]
