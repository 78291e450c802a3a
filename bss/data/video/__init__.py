"""Source `video`: a camera's own unlabelled video as a dataset (docs/video.md is the reference).

`root`: a video file, a folder of frames, or a list of either (recordings of one camera; no snippet spans two).
Splits: `snippets` (training, 3 frames t - step, t, t + step), `heldout` (snippets of contiguous held-out
chunks, for evaluation: bss.data.video.timesplit) and `test` (frames with labels and/or depth); each count caps
its split (an evenly spaced subset, as the real adapters do).

Prepare scans every frame once before writing anything: it checks sizes and decodes, measures each snippet's
motion at the prepared size (bss.data.video.motion), drops static and untrackable snippets, and prints what it
dropped and the median motion, with a warning and a suggested frame_step when that median is far from the
k world's (KITTI at 10 Hz). The SOURCES entry returns, beside the classes and the splits, a `video` entry for
the manifest (counts, intrinsics, the motion histogram) that the prepared figure draws.
"""
from __future__ import annotations

import functools
import math
import sys

import cv2
import numpy as np
from tqdm import tqdm

from bss.data.realio import DatasetError, check_splits, limit
from bss.data.snippets import SplitSource
from bss.data.video import motion, timesplit
from bss.data.video.annotations import (DEPTH_SUFFIXES, LABEL_SUFFIXES, annotation_files, read_depth,
                                        read_labels)
from bss.data.video.calibration import Geometry
from bss.data.video.decode import Recording, frame_count_hint, scan
from bss.data.video.items import load_snippet, load_test
from bss.data.video.options import VideoOptions, check, geometry

SOURCE = "video"
SPLITS = ("snippets", "heldout", "test")
HISTOGRAM_EDGES = np.logspace(-2, 3, 51)  # px: the manifest's motion histogram, 0.01 .. 1000 px, 10 bins a decade


def _scan(ds: str, recordings: list[Recording], opts: VideoOptions, cfg) -> tuple[Geometry, list[dict]]:
    """Read every frame once: the geometry (from the first frame's size) and, per recording, its scanned frame
    indices, CRC-32s and pair motions (frames i, i + step at the prepared size)."""
    hints = [frame_count_hint(r) for r in recordings]
    bar = tqdm(total=sum(h or 0 for h in hints) or None, desc=f"scan {ds}", unit="frame", disable=None)
    geo, first, out = None, "", []
    for rec in recordings:
        indices, crcs, grays, pairs = [], [], [], []
        for index, frame, crc in scan(rec, opts.start, opts.end):
            if geo is None:
                geo, first = geometry(ds, opts, frame.shape[:2], (cfg.height, cfg.width), rec.where(index)), \
                    rec.where(index)
            elif frame.shape[:2] != geo.source_size:
                raise DatasetError(f"{rec.where(index)}: frame is {frame.shape[1]}x{frame.shape[0]}, but {first} is "
                                   f"{geo.source_size[1]}x{geo.source_size[0]}: frames of mixed sizes (one camera "
                                   "at one size; resize them all, or prepare them as separate datasets)")
            indices.append(index)
            crcs.append(crc)
            grays.append(motion.gray(geo.image(cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))))
            if len(grays) > opts.frame_step:
                pairs.append(motion.pair_motion(grays[-opts.frame_step - 1], grays[-1]))
                grays.pop(0)
            bar.update(1)
        out.append({"indices": indices, "crcs": crcs, "pairs": np.array(pairs, np.float64)})
    bar.close()
    if geo is None:
        raise DatasetError(f"datasets.{ds}.root: no frames within options start {opts.start} .. end {opts.end} "
                           f"of {[r.path for r in recordings]}")
    return geo, out


def _test_items(ds: str, opts: VideoOptions, recordings, scans, geo: Geometry, classes: int
                ) -> tuple[list[tuple], dict[int, list[int]]]:
    """Test items (in time order) of every frame with a label or depth file, each file read (and checked) once,
    and per recording the positions of those frames among its scanned ones."""
    scanned = [set(s["indices"]) for s in scans]
    labels = (annotation_files(opts.labels, recordings, scanned, f"datasets.{ds}.options.labels", LABEL_SUFFIXES)
              if opts.labels else {})
    depth = (annotation_files(opts.depth, recordings, scanned, f"datasets.{ds}.options.depth", DEPTH_SUFFIXES)
             if opts.depth else {})
    for path in labels.values():
        read_labels(path, geo.source_size, classes)
    for path in depth.values():
        read_depth(path, geo.source_size)
    items, positions = [], {}
    for number, index in sorted(set(labels) | set(depth)):
        position = scans[number]["indices"].index(index)
        positions.setdefault(number, []).append(position)
        items.append((recordings[number].path, recordings[number].ref(index), scans[number]["crcs"][position],
                      labels.get((number, index), ""), depth.get((number, index), "")))
    return items, positions


def _snippets(rec: Recording, scan_: dict, step: int, keep: np.ndarray) -> list[tuple]:
    idx, crcs = scan_["indices"], scan_["crcs"]
    return [(rec.path, tuple(rec.ref(idx[k + j * step]) for j in range(3)), tuple(crcs[k + j * step] for j in range(3)))
            for k in np.nonzero(keep)[0]]


def video_splits(ds: str, cfg) -> tuple[tuple[str, ...], dict[str, SplitSource], dict]:
    """SOURCES entry: (classes, {split: SplitSource}, {"video": what prepare measured, for the manifest})."""
    check_splits(ds, SOURCE, cfg.splits, SPLITS)
    opts, recordings = check(ds, cfg)
    classes = tuple(opts.classes or ())
    if "test" in cfg.splits and not (opts.labels or opts.depth):
        raise DatasetError(f"datasets.{ds}.splits.test: needs options.labels and/or options.depth (folders of files "
                           "named after frames)")
    if (opts.labels or opts.depth) and "test" not in cfg.splits:
        raise DatasetError(f"datasets.{ds}.options: labels/depth given but splits has no test; add test: <count>")
    geo, scans = _scan(ds, recordings, opts, cfg)
    step = opts.frame_step
    counts = [max(0, len(s["indices"]) - 2 * step) for s in scans]
    if not any(counts):
        raise DatasetError(f"datasets.{ds}: too few frames for one snippet: a snippet spans 2 x frame_step + 1 = "
                           f"{2 * step + 1} frames, the longest recording has {max(len(s['indices']) for s in scans)} "
                           "within start/end (lower options.frame_step or add frames)")
    share = opts.heldout if "heldout" in cfg.splits else 0.0
    held = timesplit.heldout_chunks(counts, opts.chunk, share)
    tests, test_positions = (_test_items(ds, opts, recordings, scans, geo, len(classes)) if "test" in cfg.splits
                             else ([], {}))
    report = {"candidates": 0, "static": 0, "untracked": 0, "near_heldout": 0, "near_test": 0,
              "short_recordings": counts.count(0)}
    train, heldout, heldout_at, moving, all_motion = [], [], [], [], []
    for number, (rec, scan_, n) in enumerate(zip(recordings, scans, counts)):
        m = motion.snippet_motion(scan_["pairs"], step) if n else np.zeros(0)
        static, untracked = m < opts.static_threshold, np.isnan(m)
        ok = ~static & ~untracked
        guard = timesplit.near(held[number], 2 * step, 2 * step) & ~held[number]
        close = timesplit.near_test_frames(n, step, test_positions.get(number, []))
        keep = ok & ~held[number] & ~guard & ~close
        report["candidates"] += n
        report["static"] += int(static.sum())
        report["untracked"] += int(untracked.sum())
        report["near_heldout"] += int((ok & guard & ~held[number]).sum())
        report["near_test"] += int((ok & close & ~guard & ~held[number]).sum())
        train += _snippets(rec, scan_, step, keep)
        heldout += _snippets(rec, scan_, step, ok & held[number])
        heldout_at += [(number, int(k)) for k in np.nonzero(ok & held[number])[0]]
        moving.append(m[ok])
        all_motion.append(m)
    moving, all_motion = np.concatenate(moving), np.concatenate(all_motion)
    median = float(np.median(moving)) if moving.size else math.nan
    where = f"datasets.{ds}"
    if not moving.size:
        raise DatasetError(f"{where}: every snippet is static or untrackable ({report['static']} moved less than "
                           f"options.static_threshold {opts.static_threshold} px at {cfg.width}x{cfg.height}, "
                           f"{report['untracked']} could not be tracked; median motion "
                           f"{float(np.nanmedian(all_motion)) if np.isfinite(all_motion).any() else math.nan:.3f} "
                           "px): a standing camera, or raise options.frame_step")
    wanted = {"snippets": train, "heldout": heldout, "test": tests}
    for name in cfg.splits:
        if not wanted[name]:
            raise DatasetError(f"{where}.splits.{name}: no {name} items left ({report}); "
                               + ("lower options.chunk or add frames" if name != "test" else "check the labels"))
    suggestion = motion.suggested_step(step, median, cfg.width)
    _tell(ds, report, len(train), len(heldout), median, cfg.width, step, suggestion)
    splits, chunks = {}, {}
    if "snippets" in cfg.splits:
        splits["snippets"] = SplitSource("snippets", limit(train, cfg.splits["snippets"], "snippets"),
                                         functools.partial(load_snippet, geometry=geo))
    if "heldout" in cfg.splits:
        splits["heldout"] = SplitSource("snippets", limit(heldout, cfg.splits["heldout"], "snippets"),
                                        functools.partial(load_snippet, geometry=geo))
        # where the held-out path breaks (another recording, a dropped snippet): bss.evaluate.unlabelled's chunks
        chunks = {"heldout_chunks": timesplit.runs(limit(heldout_at, cfg.splits["heldout"], "snippets"))}
    if "test" in cfg.splits:
        splits["test"] = SplitSource("frames", limit(tests, cfg.splits["test"], "frames"),
                                     functools.partial(load_test, geometry=geo, classes=len(classes),
                                                       labels=bool(opts.labels), depth=bool(opts.depth)))
    counts_hist, _ = np.histogram(np.clip(all_motion[np.isfinite(all_motion)], HISTOGRAM_EDGES[0],
                                          HISTOGRAM_EDGES[-1]), HISTOGRAM_EDGES)
    extra = {"video": {**report, "train": len(train), "heldout": len(heldout), "test": len(tests),
                       "recordings": [{"path": r.path, "frames": len(s["indices"])} for r, s in zip(recordings, scans)],
                       "frame_step": step, "source_size": list(geo.source_size),
                       "source_intrinsics": np.array(geo.K).reshape(3, 3).tolist(),
                       "intrinsics": geo.intrinsics().tolist(), "static_threshold_px": opts.static_threshold,
                       "median_motion_px": median, "reference_motion_px": motion.REFERENCE_SHARE * cfg.width,
                       "suggested_frame_step": suggestion,
                       "motion_histogram": {"edges_px": HISTOGRAM_EDGES.tolist(), "counts": counts_hist.tolist()}},
             **chunks}
    return classes, splits, extra


def _tell(ds, report, train, heldout, median, width, step, suggestion) -> None:
    """Prepare's account of the snippets, on stderr beside the progress bars."""
    short = f" ({report['short_recordings']} recordings too short for one)" if report["short_recordings"] else ""
    print(f"prepare {ds}: {report['candidates']} snippets{short}, {report['static']} static and {report['untracked']} "
          f"untrackable dropped, {report['near_heldout']} beside held-out chunks and {report['near_test']} beside "
          f"test frames left out; {train} train, {heldout} held out; median motion {median:.2f} px "
          f"(k world at 10 Hz: {motion.REFERENCE_SHARE * width:.2f} px at this width)", file=sys.stderr)
    if suggestion is not None:
        reference = motion.REFERENCE_SHARE * width
        advice = (f"try options.frame_step {suggestion} (now {step})" if suggestion != step else
                  "frame_step is 1 already: a video of a higher frame rate would move less")
        print(f"prepare {ds}: warning: the median motion between snippet frames ({median:.2f} px) is far "
              f"{'below' if median < reference else 'above'} what the method trains well on ({reference:.2f} px at "
              f"{width} px wide, KITTI at 10 Hz); {advice}", file=sys.stderr)

