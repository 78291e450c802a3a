"""Figures (matplotlib, PNG): the qualitative grid of the paper's Figures 3 and 4, depth maps, training curves
and the contact sheet of a prepared dataset.

Every figure has a fixed size (no tight bounding box), so its pixel size is known in advance (figure_size for
the image grids). All share one class palette, one inverse-depth rendering and one atomic save.
"""
from __future__ import annotations

import csv
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; no display on the machines that run the stages
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from bss.data.classes import CLASSES, VOID  # noqa: E402
from bss.data.snippets import PreparedSplit, read_manifest  # noqa: E402
from bss.io import atomic_write  # noqa: E402

DPI = 100
PANEL_IN = 2.0  # width of one image panel, inches
LEGEND_COLS = 8
LEGEND_ROW_IN = 0.17  # height of one row of the class legend under the qualitative grid
TITLE_IN = 0.5

# Cityscapes' official colours for the 11 classes, and ScanNet's benchmark colours for its 20.
_CS_COLOURS = ((70, 130, 180), (70, 70, 70), (128, 64, 128), (244, 35, 232), (190, 153, 153), (107, 142, 35),
               (153, 153, 153), (0, 0, 142), (220, 220, 0), (220, 20, 60), (255, 0, 0))
_SN_COLOURS = ((174, 199, 232), (152, 223, 138), (31, 119, 180), (255, 187, 120), (188, 189, 34),
               (140, 86, 75), (255, 152, 150), (214, 39, 40), (197, 176, 213), (148, 103, 189),
               (196, 156, 148), (23, 190, 207), (247, 182, 210), (219, 219, 141), (255, 127, 14),
               (158, 218, 229), (44, 160, 44), (112, 128, 144), (227, 119, 194), (82, 84, 163))
OTHER_COLOUR = (128, 128, 128)  # a prediction outside the evaluated classes (sun2sn's SUN-only classes)
FIXED, BROKE = (0, 200, 0), (230, 0, 0)
CHANGED = (255, 170, 0)  # a pixel whose class stage 2 changed (no ground truth to say fixed or broken)


def palette(dataset: str) -> np.ndarray:
    """(C, 3) uint8 class colours of a dataset."""
    if dataset in ("cs", "k"):
        return np.array(_CS_COLOURS, np.uint8)
    if dataset == "sn":
        return np.array(_SN_COLOURS, np.uint8)
    if dataset == "sun":
        cmap = plt.get_cmap("tab20b")(np.linspace(0, 1, 20))[:, :3].tolist() + \
            plt.get_cmap("tab20c")(np.linspace(0, 1, 17))[:, :3].tolist()
        return (np.array(cmap) * 255).astype(np.uint8)
    raise ValueError(f"no palette for dataset {dataset!r}: expected one of {sorted(CLASSES)}")


def palette_of(classes) -> np.ndarray:
    """(C, 3) uint8 colours of a class list: its paper dataset's palette when it is one of bss.data.classes' lists
    (a dataset of any name prepared from Cityscapes, say), else one colour per class from matplotlib's tab20,
    tab20b and tab20c in turn (a user's own classes); (0, 3) for no classes."""
    classes = tuple(classes or ())
    for dataset, names in CLASSES.items():
        if classes == names:
            return palette(dataset)
    colours = np.concatenate([plt.get_cmap(name).colors for name in ("tab20", "tab20b", "tab20c")])
    return (np.resize(colours, (len(classes), 3)) * 255).astype(np.uint8)


def colorize(labels: np.ndarray, colours: np.ndarray) -> np.ndarray:
    """labels (H, W) in 0..C (C = other) or VOID -> (H, W, 3) uint8; void is black."""
    table = np.zeros((256, 3), np.uint8)
    table[: len(colours)] = colours
    table[len(colours)] = OTHER_COLOUR
    table[VOID] = 0
    return table[labels.astype(np.uint8)]


def change_map(image: np.ndarray, gt: np.ndarray, sup: np.ndarray, boot: np.ndarray) -> np.ndarray:
    """Dimmed grey input with pixels the bootstrap fixed in green and broke in red (void gt unmarked).

    image: (H, W, 3) uint8; gt, sup, boot: (H, W) labels in the evaluated class space.
    """
    grey = (0.35 * image.mean(axis=2, keepdims=True)).repeat(3, axis=2).astype(np.uint8)
    valid = gt != VOID
    grey[valid & (sup != gt) & (boot == gt)] = FIXED
    grey[valid & (sup == gt) & (boot != gt)] = BROKE
    return grey


def legend_height(entries: int) -> float:
    """Inches the qualitative grid's legend of ``entries`` swatches takes (LEGEND_COLS per row).

    The grid's legend has the classes plus 4 swatches: fixed, broken, void and (when predicted) other.
    """
    return 0.15 + LEGEND_ROW_IN * -(-entries // LEGEND_COLS)


def figure_size(rows: int, cols: int, aspect: float, extra_in: float = 0.0) -> tuple[float, float]:
    """Figure (width, height) in inches for a grid of image panels of height/width ``aspect``."""
    return cols * PANEL_IN, rows * PANEL_IN * aspect + TITLE_IN + extra_in


def _save(fig, png_path, dpi: int = DPI) -> None:
    """Write the figure to png_path atomically (bss.io) and close it."""
    try:
        atomic_write(png_path, lambda tmp: fig.savefig(tmp, dpi=dpi, format="png"))
    finally:
        plt.close(fig)


def _grid(rows, cols, aspect, extra_in=0.0):
    width, height = figure_size(rows, cols, aspect, extra_in)
    fig, axes = plt.subplots(rows, cols, figsize=(width, height), squeeze=False)
    top = 1 - TITLE_IN / height
    bottom = extra_in / height
    fig.subplots_adjust(left=0.01, right=0.99, top=top - 0.02 * (1 - bottom), bottom=bottom, wspace=0.04,
                        hspace=0.08)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    return fig, axes


def qualitative_grid(images, gts, sups, boots, class_names, colours, png_path, title: str) -> None:
    """Paper Figs. 3/4: input | ground truth | supervised | bootstrapped | fixed (green) / broke (red).

    images: list of (H, W, 3) uint8; gts, sups, boots: lists of (H, W) labels in the test class space
    (void 255 in gts, C = "other" allowed in predictions). class_names/colours: the test classes.
    """
    if not (len(images) == len(gts) == len(sups) == len(boots)) or not images:
        raise ValueError("images, gts, sups and boots must be equally long, non-empty lists")
    aspect = images[0].shape[0] / images[0].shape[1]
    fig, axes = _grid(len(images), 5, aspect, legend_height(len(class_names) + 4))
    headers = ("input", "ground truth", "supervised", "bootstrapped", "bootstrap fixed / broke")
    for r, (img, gt, sup, boot) in enumerate(zip(images, gts, sups, boots)):
        panels = (img, colorize(gt, colours), colorize(sup, colours), colorize(boot, colours),
                  change_map(img, gt, sup, boot))
        for c, panel in enumerate(panels):
            axes[r, c].imshow(panel, interpolation="nearest")
            if r == 0:
                axes[r, c].set_title(headers[c], fontsize=9)
    handles = [Patch(color=np.array(colours[i]) / 255, label=name) for i, name in enumerate(class_names)]
    if any((p == len(colours)).any() for p in list(sups) + list(boots)):
        handles.append(Patch(color=np.array(OTHER_COLOUR) / 255, label="other (not a test class)"))
    handles += [Patch(color=np.array(FIXED) / 255, label="fixed by bootstrap"),
                Patch(color=np.array(BROKE) / 255, label="broken by bootstrap"),
                Patch(color=(0, 0, 0), label="void")]
    fig.legend(handles=handles, loc="lower center", ncol=LEGEND_COLS, fontsize=6, frameon=False)
    fig.suptitle(title, fontsize=10)
    _save(fig, png_path)


def _inverse(depth: np.ndarray) -> np.ndarray:
    out = np.zeros_like(depth, dtype=np.float64)
    np.divide(1.0, depth, out=out, where=depth > 0)
    return out


def _show_inverse_depth(ax, depth: np.ndarray, aspect: str = "auto") -> None:
    """Depth (H, W) metres, 0 = none, drawn as inverse depth (magma) from its minimum to its 95th percentile
    (scale-free: the self-supervised model's depth has an arbitrary scale); no depth stays blank (white)."""
    inv = _inverse(np.asarray(depth))
    seen = inv[inv > 0]
    vmin, vmax = (seen.min(), np.percentile(seen, 95)) if seen.size else (0.0, 1.0)
    ax.imshow(np.where(inv > 0, inv, np.nan), cmap="magma", vmin=vmin, vmax=max(vmax, vmin + 1e-12),
              aspect=aspect, interpolation="nearest")


def depth_grid(images, gt_depths, predictions: dict[str, list], png_path, title: str) -> None:
    """Input | ground truth | one column per model's depth, all shown as inverse depth (magma).

    images: list of (H, W, 3) uint8; gt_depths: list of (Hd, Wd) metres (0 = none) or None entries;
    predictions: {"supervised": [(H', W') depth, ...], ...}. Each panel as _show_inverse_depth draws it.
    """
    names = list(predictions)
    if not images or any(len(v) != len(images) for v in predictions.values()) or len(gt_depths) != len(images):
        raise ValueError("images, gt_depths and every predictions list must be equally long, non-empty")
    aspect = images[0].shape[0] / images[0].shape[1]
    fig, axes = _grid(len(images), 2 + len(names), aspect)
    headers = ["input", "ground truth (inverse)"] + [f"{n} (inverse)" for n in names]
    for r, img in enumerate(images):
        axes[r, 0].imshow(img)
        panels = [gt_depths[r]] + [predictions[n][r] for n in names]
        for c, depth in enumerate(panels, start=1):
            ax = axes[r, c]
            if depth is None:
                ax.text(0.5, 0.5, "no depth", ha="center", va="center", transform=ax.transAxes)
                continue
            _show_inverse_depth(ax, depth)
        for c, header in enumerate(headers):
            if r == 0:
                axes[r, c].set_title(header, fontsize=9)
    fig.suptitle(title, fontsize=10)
    _save(fig, png_path)


def heldout_grid(images, sups, boots, sup_depths, boot_depths, class_names, colours, png_path, title: str) -> None:
    """Without labels: input | supervised | bootstrapped | changed pixels (orange on the dimmed input) | supervised
    and bootstrapped inverse depth, one row per image.

    images: list of (H, W, 3) uint8; sups, boots: lists of (H, W) labels in the model's classes (class_names,
    colours); sup_depths, boot_depths: lists of (H, W) depth, drawn as _show_inverse_depth draws it.
    """
    columns = (images, sups, boots, sup_depths, boot_depths)
    if not images or any(len(c) != len(images) for c in columns):
        raise ValueError("images, sups, boots and both depth lists must be equally long, non-empty lists")
    aspect = images[0].shape[0] / images[0].shape[1]
    fig, axes = _grid(len(images), 6, aspect, legend_height(len(class_names) + 1))
    headers = ("input", "supervised", "bootstrapped", "class changed by stage 2", "supervised depth (inverse)",
               "bootstrapped depth (inverse)")
    for r, (img, sup, boot) in enumerate(zip(images, sups, boots)):
        changed = (0.35 * img.mean(axis=2, keepdims=True)).repeat(3, axis=2).astype(np.uint8)
        changed[sup != boot] = CHANGED
        for c, panel in enumerate((img, colorize(sup, colours), colorize(boot, colours), changed)):
            axes[r, c].imshow(panel, interpolation="nearest")
        _show_inverse_depth(axes[r, 4], sup_depths[r])
        _show_inverse_depth(axes[r, 5], boot_depths[r])
        if r == 0:
            for c, header in enumerate(headers):
                axes[r, c].set_title(header, fontsize=8)
    handles = [Patch(color=np.array(colours[i]) / 255, label=name) for i, name in enumerate(class_names)]
    handles.append(Patch(color=np.array(CHANGED) / 255, label="class changed by stage 2"))
    fig.legend(handles=handles, loc="lower center", ncol=LEGEND_COLS, fontsize=6, frameon=False)
    fig.suptitle(title, fontsize=10)
    _save(fig, png_path)


TRAJECTORY_IN = 5.0  # the trajectory plot's width and height, inches


def trajectory_plot(paths: list[np.ndarray], labels: list[str], png_path, title: str) -> None:
    """Camera paths seen from above: x (right) against z (forward) of each (N, 3) path, one line per path, its
    start marked; equal axis scales, so that a turn looks as sharp as it was."""
    if not paths or len(labels) != len(paths):
        raise ValueError("paths and labels must be equally long, non-empty lists")
    fig, ax = plt.subplots(figsize=(TRAJECTORY_IN, TRAJECTORY_IN))
    fig.subplots_adjust(left=0.15, right=0.97, bottom=0.12, top=0.9)
    for path, label in zip(paths, labels):
        line, = ax.plot(path[:, 0], path[:, 2], lw=1.2, label=label)
        ax.plot(path[:1, 0], path[:1, 2], "o", color=line.get_color(), ms=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (right)", fontsize=8)
    ax.set_ylabel("z (forward)", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=7, frameon=False)
    fig.suptitle(title, fontsize=9)
    _save(fig, png_path)


def read_dvclive_tsv(path: str | Path) -> tuple[np.ndarray, np.ndarray, str]:
    """(steps, values, metric name) from one dvclive plots/metrics/*.tsv (columns step, <name>; older dvclive
    versions add a timestamp column)."""
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle, delimiter="\t"))
    if not rows:
        return np.zeros(0), np.zeros(0), Path(path).stem
    names = [k for k in rows[0] if k not in ("timestamp", "step")]
    if "step" not in rows[0] or len(names) != 1:
        raise ValueError(f"{path}: expected dvclive columns step and one metric; got {list(rows[0])}")
    steps = np.array([float(r["step"]) for r in rows])
    values = np.array([float(r[names[0]]) for r in rows])
    return steps, values, names[0]


CURVE_COLS = 3
CURVE_W_IN, CURVE_H_IN = 3.2, 2.2


def plot_training_curves(live_dir: str | Path, png_path: str | Path) -> None:
    """One panel per logged metric (every plots/metrics/**/*.tsv under a dvclive dir), value vs step."""
    metrics_dir = Path(live_dir) / "plots" / "metrics"
    tsvs = sorted(metrics_dir.rglob("*.tsv"))
    if not tsvs:
        raise ValueError(f"{metrics_dir}: no dvclive metric files (*.tsv) to plot")
    cols = min(CURVE_COLS, len(tsvs))
    rows = -(-len(tsvs) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(cols * CURVE_W_IN, rows * CURVE_H_IN + TITLE_IN), squeeze=False)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.12 / rows, top=1 - TITLE_IN / (rows * CURVE_H_IN + TITLE_IN),
                        wspace=0.35, hspace=0.6)
    for ax, tsv in zip(axes.flat, tsvs):
        steps, values, _ = read_dvclive_tsv(tsv)
        ax.plot(steps, values, lw=1)
        ax.set_title(str(tsv.relative_to(metrics_dir).with_suffix("")), fontsize=8)
        ax.set_xlabel("step", fontsize=7)
        ax.tick_params(labelsize=6)
    for ax in list(axes.flat)[len(tsvs):]:
        ax.set_visible(False)
    fig.suptitle(f"training curves: {Path(live_dir).name}", fontsize=10)
    _save(fig, png_path)


SHEET_ITEMS = 3  # items per split on the contact sheet
SHEET_DPI = 110
SHEET_PANEL_IN = 1.2  # height of one contact-sheet panel, inches


def motion_histogram(ax, video: dict) -> None:
    """A video dataset's snippet motions (its manifest's `video` entry, bss.data.video) on a log axis, with the
    static threshold, their median and the k world's reference marked."""
    hist = video["motion_histogram"]
    ax.stairs(hist["counts"], hist["edges_px"], fill=True, color="0.65")
    ax.set_xscale("log")
    edges, filled = np.asarray(hist["edges_px"]), np.nonzero(hist["counts"])[0]
    marks = [video["static_threshold_px"], video["reference_motion_px"]]
    low = min(marks + ([edges[filled[0]]] if filled.size else []))
    high = max(marks + ([edges[filled[-1] + 1]] if filled.size else []))
    ax.set_xlim(max(edges[0], low / 3), min(edges[-1], high * 3))
    for value, colour, style, label in ((video["static_threshold_px"], "tab:red", "--", "static threshold"),
                                        (video["median_motion_px"], "tab:blue", "-", "median of the kept"),
                                        (video["reference_motion_px"], "tab:green", ":", "k world at 10 Hz")):
        ax.axvline(value, color=colour, linestyle=style, label=f"{label} {value:.2f} px")
    ax.set_xlabel(f"motion between snippet frames, px at the prepared size (frame_step {video['frame_step']}; "
                  f"{video['static']} static, {video['untracked']} untrackable dropped)", fontsize=7)
    ax.set_ylabel("snippets", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.legend(fontsize=6, frameon=False)


def contact_sheet(data_dir: str | Path, png_path: str | Path, per_split: int = SHEET_ITEMS) -> None:
    """A prepared folder at a glance: RGB | inverse depth | labels of evenly spaced items of each split (every
    frame of one item of a snippet split); a panel the split has no data for is black with a caption."""
    manifest = read_manifest(data_dir)
    classes, colours = manifest["classes"], palette_of(manifest["classes"])
    rows, seen = [], set()
    for split, info in manifest["splits"].items():
        data = PreparedSplit(data_dir, split)
        n = 1 if info["frames"] > 1 else min(per_split, len(data))  # one snippet shows all its frames
        for i in np.linspace(0, len(data) - 1, n).round().astype(int):
            s = data[int(i)]
            for t in range(s.images.shape[0]):
                labels = None if s.labels is None else s.labels[t]
                if labels is not None:
                    seen.update(int(v) for v in np.unique(labels) if v != VOID)
                rows.append((f"{split}[{i}] t{t}", s.images[t], None if s.depth is None else s.depth[t], labels))
    h, w = rows[0][1].shape[:2]
    video = manifest.get("video")  # a video dataset's last row: its motion histogram (motion_histogram)
    panels = len(rows) + bool(video)
    fig, axes = plt.subplots(panels, 3, figsize=(3 * SHEET_PANEL_IN * w / max(h, 1), 1.25 * panels + 1.2),
                             squeeze=False)
    for r, (title, image, depth, labels) in enumerate(rows):
        axes[r, 0].imshow(image, interpolation="nearest")
        if depth is not None:  # its own size (real KITTI: the LiDAR's), drawn in the panel of the image
            _show_inverse_depth(axes[r, 1], depth, aspect="equal" if depth.shape == (h, w) else "auto")
        if labels is not None:
            axes[r, 2].imshow(colorize(labels, colours), interpolation="nearest")
        for c, missing in ((1, depth is None and "no depth"), (2, labels is None and "no labels")):
            if missing:
                axes[r, c].imshow(np.zeros((h, w, 3), np.uint8))
                axes[r, c].text(0.5, 0.5, missing, transform=axes[r, c].transAxes, ha="center", va="center",
                                fontsize=7, color="0.8")
        for c, ax in enumerate(axes[r]):
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(("RGB", "inverse depth", "labels")[c], fontsize=8)
        axes[r, 0].set_ylabel(title, fontsize=6, rotation=0, ha="right", va="center")
    if video:  # the three panels of the last row become one
        for ax in axes[-1]:
            ax.remove()
        motion_histogram(fig.add_subplot(axes[0, 0].get_gridspec()[-1, :]), video)
    handles = [Patch(color=colours[k] / 255, label=classes[k]) for k in sorted(seen)]
    fig.legend(handles=handles, loc="lower center", ncol=6, fontsize=6, frameon=False)
    fig.tight_layout(rect=(0, 0.04 + 0.01 * len(handles) / 6, 1, 1))
    _save(fig, png_path, dpi=SHEET_DPI)


def image_rows(rows: list[tuple[str, list[np.ndarray]]], png_path: str | Path, title: str) -> None:
    """Rows of RGB images (H, W, 3), each row with a caption on its left (reports/figures/drives.png)."""
    h, w = rows[0][1][0].shape[:2]
    cols = max(len(images) for _, images in rows)
    caption_in = 1.6
    fig, axes = plt.subplots(len(rows), cols, squeeze=False,
                             figsize=(cols * PANEL_IN + caption_in, len(rows) * PANEL_IN * h / w + TITLE_IN))
    for r, (caption, images) in enumerate(rows):
        for c, ax in enumerate(axes[r]):
            ax.imshow(images[c] if c < len(images) else np.zeros((h, w, 3), np.uint8), interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
        axes[r, 0].set_ylabel(caption, fontsize=6, rotation=0, ha="right", va="center")
    fig.suptitle(title, fontsize=9)
    width, height = fig.get_size_inches()
    fig.subplots_adjust(left=caption_in / width, right=0.99, top=1 - TITLE_IN / height, bottom=0.01, wspace=0.03,
                        hspace=0.06)
    _save(fig, png_path)


def not_run_figure(png_path: str | Path, reason: str) -> None:
    """A small PNG that stands where a stage's figure would be when the stage was not run (bss.not_run)."""
    fig = plt.figure(figsize=(6.0, 1.2))
    fig.text(0.5, 0.5, f"not run: {reason}", ha="center", va="center", wrap=True, fontsize=9)
    _save(fig, png_path)
