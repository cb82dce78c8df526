"""``suitcap compare``: the paper's Tables 6 and 7 and the end-to-end label figures (§6) in one command.

::

    suitcap compare --captures CAP [CAP ...] --out DIR [--detectors cnn,harris,shitomasi]
                    [--classifiers cnn,tesseract] [--pipelines cnn+cnn,shitomasi+tesseract]
                    [--base-config configs/cnn.yaml] [--max-images N] [--force]

Every image of every capture goes once through, in one process:

* **Table 6** (corner detectors): each corner-detector plugin alone (``Pipeline.detect_corners``),
  scored with the scorer's corner metrics (``suitcap.eval.eval_image``, tolerance
  ``eval.MATCH_PX`` = 1.5 px): TP / FN / FP, recall, precision, localisation error; summed over
  the images; plus seconds per image.
* **Table 7** (code recognition): the quad classifiers on the *same* candidates: the base
  config's detector → ``_core.candidate_quads`` (with the base's ``candidate_quads`` options) →
  each candidate labelled against the truth by ``suitcap.cnn.quaddata.image_samples`` (the
  RejectorNet / RecogNet training-data labeling: *valid* iff its four corners match (≤
  ``quaddata.MATCH_PX`` = 1 px) the four corners of a ``visible`` code square in cyclic order, its
  upright orientation o being the candidate corner on the square's ``corners[0]``; *ignored* when
  it matches a square that is not cleanly visible, or matches only within ``quaddata.LOOSE_PX``;
  *invalid* otherwise) → each classifier's ``Pipeline.classify_quads``. Per classifier: valid
  quads, correct (code and orientation), wrong code / wrong orientation, rejected valid quads,
  accepted invalid candidates (false accepts), accuracy = correct / valid, seconds per image.
* **End-to-end labels** (§6.1 "Overall performance"): each detector+classifier pair through
  ``Pipeline.process_image``, its labels scored with ``eval_image`` (labeled fraction of the
  visible corners, wrong labels), with the stage timings.

**Configs.** Every pipeline is the base config with its ``corner_detector`` and/or
``quad_classifier`` block swapped; the C++ config rejects options a plugin does not know (the
base's ``sha256`` pin means nothing to ``harris``), so a one-line ``plugin=`` override is not
enough. A swapped-in plugin keeps the base's block when the base uses that plugin; otherwise it
takes the block of the first config next to the base (sorted by file name) that uses it, so each
plugin runs with its shipped settings (``classic-harris.yaml``'s ``quality_level``,
``cnn.yaml``'s pinned model); else the plugin's defaults. compare.json records the exact YAML of
every pipeline and where each block came from.

**Defaults.** A plugin named in a default list that is not installed (the ``cnn`` quad classifier
before it exists) is skipped with a note; one named explicitly is an error (exit 2, naming the
option and the plugin). ``--max-images N`` takes the first N images of each capture in frame-major
order (frame 0 of every camera first).

Outputs (written atomically, at the end): ``OUT/compare.json`` (``suitcap.compare`` v1: every
figure overall and per capture, per-image rows, the configs) and ``OUT/compare.md`` (the tables in
the paper's layout, also printed). Progress (image k/n, rate, ETA) goes to stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from . import eval as E

DEFAULT_DETECTORS = ("cnn", "harris", "shitomasi")
DEFAULT_CLASSIFIERS = ("cnn", "tesseract")
DEFAULT_PIPELINES = ("cnn+cnn", "shitomasi+tesseract")  # the paper's system and its classic baseline
DEFAULT_BASE_CONFIG = "configs/cnn.yaml"
OWNED = ("compare.json", "compare.md")
STAGES = ("corner_detector", "quad_classifier")
WARMUP_QUADS = 8  # candidates classified once per pipeline before timing (TorchScript's first calls are slow)
WRONG_LABELS_KEPT = 50  # wrong labels listed per pipeline in the JSON
_CANDIDATE_SRC = "candidate"  # quaddata.image_samples' source tag of a run-time candidate (extras get a suffix)


class CompareError(ValueError):
    """Bad input; ``option`` names the command-line option it came from."""

    def __init__(self, option: str, message: str):
        super().__init__(f"{option}: {message}")
        self.option = option


# --------------------------------------------------------------------------
# configs
# --------------------------------------------------------------------------
def _read_yaml(path: Path, option: str) -> dict:
    import yaml

    try:
        with open(path, encoding="utf-8") as f:
            doc = yaml.safe_load(f)
    except FileNotFoundError:
        raise CompareError(option, f"{path}: file not found") from None
    except (OSError, yaml.YAMLError) as e:
        raise CompareError(option, f"{path}: cannot read the config: {e}") from None
    if not isinstance(doc, dict):
        raise CompareError(option, f"{path}: expected a mapping of config blocks")
    return doc


class Configs:
    """Derived pipeline configs: the base with stage blocks swapped (see the module docstring)."""

    def __init__(self, base_path, tmp_dir):
        self.base_path = Path(base_path).resolve()
        self.base = _read_yaml(self.base_path, "--base-config")
        self.tmp_dir = Path(tmp_dir)
        self._siblings = None
        # plugin_path is relative to the config file; the derived files live elsewhere
        pp = self.base.get("plugin_path") or []
        self.plugin_path = [str((self.base_path.parent / p).resolve()) for p in pp]

    def base_plugin(self, stage: str) -> str:
        blk = self.base.get(stage)
        if not isinstance(blk, dict) or "plugin" not in blk:
            raise CompareError("--base-config", f"{self.base_path}: block '{stage}' has no 'plugin'")
        return str(blk["plugin"])

    def siblings(self):
        if self._siblings is None:
            self._siblings = []
            for p in sorted(self.base_path.parent.glob("*.y*ml")):
                if p.resolve() == self.base_path:
                    continue
                try:
                    self._siblings.append((p, _read_yaml(p, "--base-config")))
                except CompareError:
                    pass  # a broken neighbour is not our input
        return self._siblings

    def block(self, stage: str, plugin: str):
        """(block dict, where it came from) for ``stage`` run by ``plugin``."""
        if self.base_plugin(stage) == plugin:
            return dict(self.base[stage]), f"{self.base_path.name} (base)"
        for p, doc in self.siblings():
            blk = doc.get(stage)
            if isinstance(blk, dict) and str(blk.get("plugin")) == plugin:
                return dict(blk), p.name
        return {"plugin": plugin}, "plugin defaults"

    def make(self, name: str, **plugins) -> dict:
        """Write the config of pipeline ``name`` with the given stage plugins; returns its record."""
        import yaml

        doc = json.loads(json.dumps(self.base))
        sources = {}
        for stage, plugin in plugins.items():
            doc[stage], sources[stage] = self.block(stage, plugin)
        for stage in STAGES:
            sources.setdefault(stage, f"{self.base_path.name} (base)")
        if self.plugin_path:
            doc["plugin_path"] = self.plugin_path
        text = f"# suitcap compare: pipeline {name}, derived from {self.base_path}\n" + yaml.safe_dump(
            doc, sort_keys=False
        )
        path = self.tmp_dir / f"{name.replace('+', '_')}.yaml"
        path.write_text(text, encoding="utf-8")
        return {
            "name": name,
            "path": str(path),
            "shown_as": f"config {name} (derived from {self.base_path.name})",
            "yaml": text,
            "sources": sources,
            "plugins": {s: doc[s]["plugin"] for s in STAGES},
        }

    def candidate_options(self) -> list[tuple[str, str]]:
        return _candidate_options(self.base, self.base_path, "--base-config")


def _candidate_options(doc: dict, path, option: str) -> list[tuple[str, str]]:
    blk = doc.get("candidate_quads") or {}
    if not isinstance(blk, dict):
        raise CompareError(option, f"{path}: block 'candidate_quads' is not a mapping")
    return [(str(k), _yaml_scalar(v)) for k, v in blk.items()]


def config_candidate_options(path, option: str = "--config") -> list[tuple[str, str]]:
    """The ``candidate_quads`` block of the config file ``path`` as (name, value) strings: the options the
    pipeline makes its candidates with."""
    return _candidate_options(_read_yaml(Path(path), option), path, option)


def _yaml_scalar(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def _plugin_dirs(extra) -> list[str]:
    import suitcap

    return list(suitcap.plugin_dirs()) + list(extra)


def available_plugins(extra_dirs=()) -> dict[str, list[str]]:
    """stage -> sorted plugin names found on the search path (manifests only, nothing loaded)."""
    from suitcap import _core

    out: dict[str, set] = {}
    for m in _core.list_plugins(_plugin_dirs(extra_dirs)):
        out.setdefault(m["stage"], set()).add(m["name"])
    return {k: sorted(v) for k, v in out.items()}


def _names(value, default, stage_of, avail, option, notes):
    """The list an option names; defaults skip what is not installed (with a note), explicit names must exist."""
    explicit = value is not None
    items = [s.strip() for s in (value.split(",") if explicit else default) if s.strip()]
    out = []
    for it in items:
        missing = [(st, nm) for st, nm in stage_of(it) if nm not in avail.get(st, [])]
        if missing:
            st, nm = missing[0]
            msg = f"no {st} plugin named '{nm}' (available: {', '.join(avail.get(st, [])) or 'none'})"
            if explicit:
                raise CompareError(option, msg)
            notes.append(f"{option} default '{it}' skipped: {msg}")
            continue
        if it not in out:
            out.append(it)
    return out


def _split_pipeline(spec: str) -> tuple[str, str]:
    parts = spec.split("+")
    if len(parts) != 2 or not all(parts):
        raise CompareError("--pipelines", f"'{spec}': expected DETECTOR+CLASSIFIER, e.g. cnn+cnn")
    return parts[0], parts[1]


def _pipeline(rec: dict, option: str, dirs):
    from suitcap import _core

    try:
        return _core.Pipeline(rec["path"], [], dirs)
    except _core.Error as e:
        raise CompareError(option, str(e).replace(rec["path"], rec["shown_as"])) from None


# --------------------------------------------------------------------------
# captures
# --------------------------------------------------------------------------
def capture_images(cap_dir, max_images=None) -> list[dict]:
    """The images of a capture, frame-major (every camera of frame 0 first), at most ``max_images``."""
    cap_dir = os.fspath(cap_dir)
    if not os.path.isdir(cap_dir):
        raise CompareError("--captures", f"{cap_dir}: no such folder")
    cj = os.path.join(cap_dir, "capture.json")
    if not os.path.isfile(cj):
        raise CompareError("--captures", f"{cap_dir}: no capture.json (not a capture folder, or an unfinished one)")
    try:
        cap = E._load_json(cj)
        cams, frames = E._capture_layout(cap_dir)
    except E.EvalError as e:
        raise CompareError("--captures", str(e)) from None
    if str(cap.get("bayer", "none")) != "none":
        raise CompareError("--captures", f"{cap_dir}: Bayer captures are not supported (bayer={cap['bayer']})")
    pattern = cap.get("image_pattern", "images/{camera}/{frame}.png")
    digits = int(cap.get("frame_digits", 6))
    out = []
    for f in frames:
        for cam in cams:
            out.append(
                {
                    "capture": cap_dir,
                    "camera": cam,
                    "frame": f,
                    "image": os.path.join(cap_dir, pattern.format(camera=cam, frame=f"{f:0{digits}d}")),
                    "truth": os.path.join(cap_dir, "truth", "images", cam, f"{f:06d}.json"),
                }
            )
    return out[:max_images] if max_images else out


def _read_grey(path):
    import cv2

    img = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise CompareError("--captures", f"{path}: cannot read the image")
    return img


def _labeling_truth(t: dict) -> dict:
    """The truth with ``state`` on every corner and square (the patch scene has only the flags)."""
    corners = []
    for c in t["corners"]:
        st = c.get("state") or ("visible" if c.get("visible") else "hidden")
        corners.append(dict(c, state=st))
    squares = []
    for s in t["squares"]:
        st = s.get("state") or ("visible" if s.get("fully_visible") else "hidden")
        squares.append(dict(s, state=st))
    return dict(t, corners=corners, squares=squares)


class _CandidateLabels:
    """A ``quaddata`` sink that keeps each run-time candidate's label and code (not the extra samples)."""

    def __init__(self):
        self.label, self.code, self.pix = [], [], []

    def add(self, img, label, code, src):
        if src == _CANDIDATE_SRC:
            self.label.append(int(label))
            self.code.append(code)
            self.pix.append(img)


def label_candidates(grey, truth: dict, corners: np.ndarray, pixels: np.ndarray, options=()):
    """Per candidate: upright orientation 0..3 (valid), −1 (invalid) or −2 (ignored), and the truth code.

    The labeling is ``quaddata.image_samples`` (the training data's); it generates the candidates
    itself with the ``candidate_quads`` ``options`` that made ``pixels`` (name, value strings), and its
    candidates are checked to be exactly ``pixels``.
    """
    from .cnn import quaddata

    sink = _CandidateLabels()
    counts = quaddata.image_samples(
        grey, _labeling_truth(truth), corners, np.random.default_rng(0), sink, _CANDIDATE_SRC, options
    )
    same = counts["candidates"] == len(pixels) and (
        len(pixels) == 0 or np.array_equal(np.stack(sink.pix), pixels[:, 0])
    )
    if not same:
        raise CompareError(
            "--base-config",
            "the candidates to label are not the ones its candidate_quads options make "
            "(suitcap.cnn.quaddata's generator)",
        )
    return np.array(sink.label, np.int64), sink.code


def score_classifier(results, labels: np.ndarray, codes: list) -> dict:
    """One image's classifier decisions against the candidate labels (see the module docstring)."""
    seen = set()
    n = {"correct": 0, "wrong_code": 0, "wrong_orientation": 0, "false_accepts": 0, "accepted_ignored": 0}
    n["unread"] = 0  # valid-looking squares reported without a code (report_unread): not reads
    for cand, orient, code, _conf in results:
        cand = int(cand)
        if code == "":
            n["unread"] += 1
            continue
        if cand in seen or not 0 <= cand < len(labels):
            n["false_accepts"] += int(cand not in seen)  # an out-of-range index is no valid quad
            seen.add(cand)
            continue
        seen.add(cand)
        lab = int(labels[cand])
        if lab >= 0:
            if code != codes[cand]:
                n["wrong_code"] += 1
            elif int(orient) != lab:
                n["wrong_orientation"] += 1
            else:
                n["correct"] += 1
        elif lab == -1:
            n["false_accepts"] += 1
        else:
            n["accepted_ignored"] += 1
    valid = int((labels >= 0).sum())
    n["wrong"] = n["wrong_code"] + n["wrong_orientation"]
    n.update(
        {
            "candidates": int(len(labels)),
            "valid": valid,
            "ignored": int((labels == -2).sum()),
            "invalid": int((labels == -1).sum()),
            "accepted": len(seen),
            "rejected": valid - n["correct"] - n["wrong"],
        }
    )
    return n


# --------------------------------------------------------------------------
# aggregation
# --------------------------------------------------------------------------
def _sum(recs, key):
    return int(sum(r[key] for r in recs))


def _secs(recs):
    s = [r["s"] for r in recs]
    return {
        "s_per_image": float(np.mean(s)) if s else None,
        "s_per_image_median": float(statistics.median(s)) if s else None,
    }


def _corner_summary(recs):
    loc = np.concatenate([r["_loc"] for r in recs]) if recs else np.zeros(0)
    tp, fn, fp = _sum(recs, "tp"), _sum(recs, "fn"), _sum(recs, "fp")
    out = {"images": len(recs)}
    for k in ("visible", "detections", "tp", "fn", "fp", "ignored", "ignored_ambiguous"):
        out[k] = _sum(recs, k)
    out.update(
        {
            "recall": E._ratio(tp, tp + fn),
            "precision": E._ratio(tp, tp + fp),
            "loc_err_px": E._stats(loc, E.LOC_PCTS),
        }
    )
    out.update(_secs(recs))
    return out


_CLS_KEYS = (
    "candidates",
    "valid",
    "ignored",
    "invalid",
    "accepted",
    "correct",
    "wrong",
    "wrong_code",
    "wrong_orientation",
    "rejected",
    "false_accepts",
    "accepted_ignored",
)


def _classifier_summary(recs):
    out = {"images": len(recs)}
    out.update({k: _sum(recs, k) for k in _CLS_KEYS})
    out["accuracy"] = E._ratio(out["correct"], out["valid"])
    out["accuracy_of_accepted"] = E._ratio(out["correct"], out["correct"] + out["wrong"])
    out.update(_secs(recs))
    return out


_E2E_KEYS = (
    "visible",
    "detections",
    "tp",
    "fn",
    "fp",
    "candidates",
    "labels",
    "labels_correct",
    "labels_wrong",
    "labels_wrong_near_invisible_truth",
    "labels_wrong_mislocated",
    "labels_wrong_id",
    "labels_ambiguous_correct",
    "labeled_ids",
    "quads",
    "quads_correct",
    "quads_wrong",
    "code_n",
    "code_correct",
)


def _pipeline_summary(recs):
    out = {"images": len(recs)}
    s = {k: _sum(recs, k) for k in _E2E_KEYS}
    out.update(
        {
            "visible": s["visible"],
            "labels": s["labels"],
            "labels_correct": s["labels_correct"],
            "labels_wrong": s["labels_wrong"],
            "labels_wrong_near_invisible_truth": s["labels_wrong_near_invisible_truth"],
            "labels_wrong_mislocated": s["labels_wrong_mislocated"],
            "labels_wrong_id": s["labels_wrong_id"],
            "labels_ambiguous_correct": s["labels_ambiguous_correct"],
            "labeled_ids": s["labeled_ids"],
            "labeled_fraction": E._ratio(s["labeled_ids"], s["visible"]),
            "corners": {
                "detections": s["detections"],
                "tp": s["tp"],
                "fn": s["fn"],
                "fp": s["fp"],
                "recall": E._ratio(s["tp"], s["tp"] + s["fn"]),
                "precision": E._ratio(s["tp"], s["tp"] + s["fp"]),
            },
            "candidates": s["candidates"],
            "candidates_per_image": E._ratio(s["candidates"], len(recs)),
            "quads": {"accepted": s["quads"], "correct": s["quads_correct"], "wrong": s["quads_wrong"]},
            "codes": {
                "geometry_correct": s["code_n"],
                "correct": s["code_correct"],
                "accuracy": E._ratio(s["code_correct"], s["code_n"]),
            },
            "timings_ms_mean": {
                k: float(np.mean([r["timings_ms"][k] for r in recs])) if recs else None
                for k in ("corners", "quads", "classify", "label")
            },
            "wrong_list": [w for r in recs for w in r["_wrong"]][:WRONG_LABELS_KEPT],
        }
    )
    out.update(_secs(recs))
    return out


def _grouped(recs, summarise, cap_names):
    out = summarise(recs)
    out["per_capture"] = {name: summarise([r for r in recs if r["capture"] == cap]) for cap, name in cap_names.items()}
    return out


def _capture_names(caps) -> dict:
    base = {c: os.path.basename(os.path.normpath(c)) for c in caps}
    dup = {n for n in base.values() if list(base.values()).count(n) > 1}
    return {c: (c if base[c] in dup else base[c]) for c in caps}


# --------------------------------------------------------------------------
# the run
# --------------------------------------------------------------------------
def _progress(k, n, t0, what, quiet):
    if quiet:
        return
    el = time.perf_counter() - t0
    rate = k / el if el > 0 else 0.0
    eta = (n - k) / rate if rate > 0 else math.inf
    print(
        f"[compare] image {k}/{n} {what}  {rate:.2f} img/s  elapsed {el:.0f} s  ETA {eta:.0f} s",
        file=sys.stderr,
        flush=True,
    )


def compare(
    captures,
    base_config=DEFAULT_BASE_CONFIG,
    detectors=None,
    classifiers=None,
    pipelines=None,
    max_images=None,
    quiet=False,
) -> dict:
    """Run the comparison; returns the ``suitcap.compare`` result (see the module docstring).

    ``detectors`` / ``classifiers`` / ``pipelines``: comma-separated strings as on the command
    line, or None for the defaults. Raises :class:`CompareError` for bad input.
    """
    from suitcap import _core

    if max_images is not None and max_images < 1:
        raise CompareError("--max-images", f"expected a positive number, got {max_images}")
    if not captures:
        raise CompareError("--captures", "no capture given")
    items = [it for c in captures for it in capture_images(c, max_images)]
    cap_names = _capture_names(list(dict.fromkeys(it["capture"] for it in items)))
    notes: list[str] = []
    with tempfile.TemporaryDirectory(prefix="suitcap-compare-") as tmp:
        cfg = Configs(base_config, tmp)
        dirs = _plugin_dirs(cfg.plugin_path)
        avail = available_plugins(cfg.plugin_path)
        dets = _names(detectors, DEFAULT_DETECTORS, lambda d: [("corner_detector", d)], avail, "--detectors", notes)
        clss = _names(
            classifiers, DEFAULT_CLASSIFIERS, lambda c: [("quad_classifier", c)], avail, "--classifiers", notes
        )
        pipes = _names(
            pipelines,
            DEFAULT_PIPELINES,
            lambda p: list(zip(STAGES, _split_pipeline(p), strict=True)),
            avail,
            "--pipelines",
            notes,
        )
        base_det = cfg.base_plugin("corner_detector")
        cfg.base_plugin("quad_classifier")  # checks the block exists
        if clss and base_det not in avail.get("corner_detector", []):
            raise CompareError("--base-config", f"its corner detector '{base_det}' is not installed")
        cq_opts = cfg.candidate_options()
        configs, det_p, cls_p, e2e_p = {}, {}, {}, {}
        for d in dets:
            rec = configs[f"detector:{d}"] = cfg.make(f"det-{d}", corner_detector=d)
            det_p[d] = _pipeline(rec, "--detectors", dirs)
        base_p = None
        if clss and base_det not in det_p:
            rec = configs[f"detector:{base_det}"] = cfg.make(f"det-{base_det}", corner_detector=base_det)
            base_p = _pipeline(rec, "--base-config", dirs)
        for c in clss:
            rec = configs[f"classifier:{c}"] = cfg.make(f"cls-{c}", quad_classifier=c)
            cls_p[c] = _pipeline(rec, "--classifiers", dirs)
        for p in pipes:
            d, c = _split_pipeline(p)
            rec = configs[f"pipeline:{p}"] = cfg.make(f"pipe-{d}+{c}", corner_detector=d, quad_classifier=c)
            e2e_p[p] = _pipeline(rec, "--pipelines", dirs)
        for n in notes:
            print(f"suitcap compare: note: {n}", file=sys.stderr)

        suits = {}
        rec_det, rec_cls, rec_e2e, per_image = [], [], [], []
        t0 = time.perf_counter()
        for k, it in enumerate(items):
            cap = it["capture"]
            grey = _read_grey(it["image"])
            truth = E._load_json(it["truth"])
            if cap not in suits and e2e_p:
                try:
                    suits[cap] = _core.Suit.from_file(os.path.join(cap, "suit.json"))
                except _core.Error as e:
                    raise CompareError("--captures", str(e)) from None
            tag = {"capture": cap, "camera": it["camera"], "frame": it["frame"]}
            row = dict(tag, capture=cap_names[cap], detectors={}, classifiers={}, pipelines={})
            if k == 0:
                _warm_up(grey, [*det_p.values(), *([base_p] if base_p else [])], list(e2e_p.values()), cq_opts)
            # ---- Table 6 ----
            base_corners = None
            for d, p in det_p.items():
                ts = time.perf_counter()
                c = np.array(p.detect_corners(grey), np.float64).reshape(-1, 3)
                dt = time.perf_counter() - ts
                r = E.eval_image(truth, {"corners": c[:, :2].tolist()}, truth_path=it["truth"], run_path=f"<{d}>")
                keys = ("visible", "detections", "tp", "fn", "fp", "ignored", "ignored_ambiguous")
                rec = dict(tag, det=d, s=dt, _loc=r["_loc_err"], **{x: r[x] for x in keys})
                rec_det.append(rec)
                row["detectors"][d] = {x: rec[x] for x in ("s", *keys)}
                if d == base_det:
                    base_corners = c
            # ---- Table 7 ----
            if cls_p:
                if base_corners is None:
                    base_corners = np.array(base_p.detect_corners(grey), np.float64).reshape(-1, 3)
                try:
                    _, pixels, _ = _core.candidate_quads(grey, [tuple(x) for x in base_corners[:, :2]], cq_opts)
                except _core.Error as e:
                    raise CompareError("--base-config", f"candidate_quads: {e}") from None
                labels, codes = label_candidates(grey, truth, base_corners, pixels, cq_opts)
                for c, p in cls_p.items():
                    if k == 0 and len(pixels):
                        p.classify_quads(pixels[:WARMUP_QUADS])
                    ts = time.perf_counter()
                    res = p.classify_quads(pixels) if len(pixels) else []
                    dt = time.perf_counter() - ts
                    sc = score_classifier(res, labels, codes)
                    rec_cls.append(dict(tag, cls=c, s=dt, **sc))
                    row["classifiers"][c] = dict(sc, s=dt)
            # ---- end to end ----
            for name, p in e2e_p.items():
                ts = time.perf_counter()
                r = p.process_image(grey, suits[cap])
                dt = time.perf_counter() - ts
                run = {
                    "corners": np.asarray(r["corners"])[:, :2].tolist(),
                    "quads": [{"code": q["code"], "corners": list(q["corners"])} for q in r["quads"]],
                    "labels": [list(x) for x in r["labels"]],
                    "counts": {"candidates": int(r["num_candidates"])},
                }
                ev = E.eval_image(truth, run, truth_path=it["truth"], run_path=f"<{name}>")
                rec = dict(tag, s=dt, timings_ms=dict(r["timings_ms"]), candidates=int(r["num_candidates"]))
                rec.update({x: ev[x] for x in _E2E_KEYS if x != "candidates"})
                rec["_wrong"] = ev["_wrong_labels"]
                rec["pipeline"] = name
                rec_e2e.append(rec)
                keys = ("s", "timings_ms", "candidates", "visible", "labels_correct", "labels_wrong", "labeled_ids")
                row["pipelines"][name] = {x: rec[x] for x in keys}
            per_image.append(row)
            _progress(k + 1, len(items), t0, f"{cap_names[cap]}/{it['camera']}/{it['frame']:06d}", quiet)
        wall = time.perf_counter() - t0

    def by(recs, key, name):
        return [r for r in recs if r[key] == name]

    return {
        "format": "suitcap.compare",
        "version": 1,
        "base_config": str(cfg.base_path),
        "captures": [
            {"path": c, "name": n, "images": sum(1 for it in items if it["capture"] == c)} for c, n in cap_names.items()
        ],
        "images": len(items),
        "max_images_per_capture": max_images,
        "match_px": E.MATCH_PX,
        "quad_match_px": _quad_match_px() if clss else None,
        "notes": notes,
        "wall_s": wall,
        "corners": {d: _grouped(by(rec_det, "det", d), _corner_summary, cap_names) for d in dets},
        "classifiers": {
            "detector": base_det if clss else None,
            "per_classifier": {c: _grouped(by(rec_cls, "cls", c), _classifier_summary, cap_names) for c in clss},
        },
        "pipelines": {p: _grouped(by(rec_e2e, "pipeline", p), _pipeline_summary, cap_names) for p in pipes},
        "configs": {k: {x: v[x] for x in ("yaml", "sources", "plugins")} for k, v in configs.items()},
        "per_image": per_image,
    }


def _warm_up(grey, detector_pipes, full_pipes, cq_opts):
    """Untimed first calls (TorchScript compiles and optimises on its first runs): every detector,
    and the classifier of every end-to-end pipeline on a few of its candidates."""
    from suitcap import _core

    for p in detector_pipes:
        p.detect_corners(grey)
    for p in full_pipes:
        c = [tuple(x[:2]) for x in p.detect_corners(grey)]
        _, px, _ = _core.candidate_quads(grey, c, cq_opts)
        if len(px):
            p.classify_quads(px[:WARMUP_QUADS])


def _quad_match_px():
    from .cnn import quaddata

    return {"match_px": quaddata.MATCH_PX, "loose_px": quaddata.LOOSE_PX}


# --------------------------------------------------------------------------
# tables
# --------------------------------------------------------------------------
def _f(v, fmt="{:.3f}"):
    return "-" if v is None else fmt.format(v)


def _pc(v):
    return "-" if v is None else f"{100.0 * v:.2f}%"


def _md_table(header, rows, align=None):
    align = align or ["---"] + ["---:"] * (len(header) - 1)
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    lines += ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]
    return lines


def format_markdown(r: dict) -> str:
    caps = ", ".join(f"{c['name']} ({c['images']})" for c in r["captures"])
    out = [
        "# suitcap compare",
        "",
        f"Captures (images): {caps}; {r['images']} images. Base config: `{r['base_config']}`.",
    ]
    for n in r["notes"]:
        out.append(f"Note: {n}")
    C = r["corners"]
    if C:
        dets = list(C)
        vis = next(iter(C.values()))["visible"]
        out += [
            "",
            f"## Table 6: corner detectors (match within {r['match_px']:g} px; {vis} visible truth corners)",
            "",
        ]
        rows = [
            ["True positives", *[C[d]["tp"] for d in dets]],
            ["False negatives", *[C[d]["fn"] for d in dets]],
            ["False positives", *[C[d]["fp"] for d in dets]],
            ["Recall", *[_f(C[d]["recall"]) for d in dets]],
            ["Precision", *[_f(C[d]["precision"]) for d in dets]],
            ["Localisation error, mean (px)", *[_f(C[d]["loc_err_px"]["mean"], "{:.4f}") for d in dets]],
            ["Localisation error, p99 (px)", *[_f(C[d]["loc_err_px"]["p99"], "{:.4f}") for d in dets]],
            ["Seconds per image", *[_f(C[d]["s_per_image"], "{:.4f}") for d in dets]],
        ]
        out += _md_table(["", *dets], rows)
    K = r["classifiers"]["per_classifier"]
    if K:
        cls = list(K)
        first = next(iter(K.values()))
        out += [
            "",
            f"## Table 7: code recognition (candidates from the `{r['classifiers']['detector']}` detector; "
            f"{first['candidates']} candidates, {first['valid']} valid quads; accuracy = correct / valid)",
            "",
        ]
        rows = [
            [f"{name} ({next(iter(K.values()))['per_capture'][name]['valid']} valid)"]
            + [_pc(K[c]["per_capture"][name]["accuracy"]) for c in cls]
            for name in first["per_capture"]
        ]
        if len(rows) > 1:
            rows.append([f"all ({first['valid']} valid)", *[_pc(K[c]["accuracy"]) for c in cls]])
        out += _md_table(["", *cls], rows)
        out.append("")
        rows = [
            [
                c,
                K[c]["valid"],
                K[c]["correct"],
                K[c]["wrong_code"],
                K[c]["wrong_orientation"],
                K[c]["rejected"],
                K[c]["false_accepts"],
                K[c]["accepted_ignored"],
                _pc(K[c]["accuracy"]),
                _pc(K[c]["accuracy_of_accepted"]),
                _f(K[c]["s_per_image"], "{:.3f}"),
            ]
            for c in cls
        ]
        out += _md_table(
            [
                "classifier",
                "valid quads",
                "correct",
                "wrong code",
                "wrong orientation",
                "rejected valid",
                "false accepts",
                "accepted ignored",
                "accuracy",
                "accuracy of accepted",
                "s / image",
            ],
            rows,
        )
    P = r["pipelines"]
    if P:
        out += ["", "## End-to-end labels (§6.1 Overall performance)", ""]
        rows = []
        for p, s in P.items():
            t = s["timings_ms_mean"]
            rows.append(
                [
                    p,
                    s["visible"],
                    s["labeled_ids"],
                    _pc(s["labeled_fraction"]),
                    f"{s['labels_wrong']} ({s.get('labels_wrong_id', '-')} wrong ids)",
                    f"{s['quads']['accepted']} ({s['quads']['wrong']} wrong)",
                    _f(s["candidates_per_image"], "{:.0f}"),
                    _f(s["s_per_image"], "{:.3f}"),
                    " / ".join(_f(t[k], "{:.0f}") for k in ("corners", "quads", "classify", "label")),
                ]
            )
        out += _md_table(
            [
                "pipeline",
                "visible corners",
                "labeled",
                "labeled fraction",
                "wrong labels",
                "accepted quads",
                "candidates / image",
                "s / image",
                "corners / quads / classify / label (ms)",
            ],
            rows,
        )
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------
# command line
# --------------------------------------------------------------------------
HELP = "the paper's Tables 6 and 7 (corner detectors, code recognition) and end-to-end labels"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--captures", nargs="+", required=True, metavar="DIR", help="studio capture folders (with truth/)")
    p.add_argument("--out", required=True, help="output folder for compare.json and compare.md")
    p.add_argument(
        "--detectors",
        help=f"corner-detector plugins for Table 6, comma-separated (default {','.join(DEFAULT_DETECTORS)})",
    )
    p.add_argument(
        "--classifiers",
        help=f"quad-classifier plugins for Table 7, comma-separated (default {','.join(DEFAULT_CLASSIFIERS)})",
    )
    p.add_argument(
        "--pipelines",
        help=f"DETECTOR+CLASSIFIER pairs run end to end, comma-separated (default {','.join(DEFAULT_PIPELINES)})",
    )
    p.add_argument(
        "--base-config", default=DEFAULT_BASE_CONFIG, help="config the pipelines derive from (default %(default)s)"
    )
    p.add_argument("--max-images", type=int, help="at most N images of each capture (frame-major)")
    p.add_argument("--force", action="store_true", help="replace compare.json / compare.md in a non-empty --out")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def run(a: argparse.Namespace) -> int:
    from suitcap.synth.cameramodel import atomic_write_bytes

    out = os.fspath(a.out)
    try:
        if os.path.exists(out) and not os.path.isdir(out):
            raise CompareError("--out", f"{out}: not a folder")
        if os.path.isdir(out) and os.listdir(out) and not a.force:
            raise CompareError("--out", f"{out}: folder is not empty (use --force)")
        r = compare(a.captures, a.base_config, a.detectors, a.classifiers, a.pipelines, a.max_images, a.quiet)
    except CompareError as e:
        print(f"suitcap compare: {e}", file=sys.stderr)
        return 2
    except E.EvalError as e:
        print(f"suitcap compare: {e}", file=sys.stderr)
        return 1
    md = format_markdown(r)
    os.makedirs(out, exist_ok=True)
    E.write_json_atomic(os.path.join(out, "compare.json"), r)
    atomic_write_bytes(os.path.join(out, "compare.md"), md.encode("utf-8"))
    print(md, end="")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m suitcap.compare", description=HELP)
    add_arguments(ap)
    return run(ap.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
