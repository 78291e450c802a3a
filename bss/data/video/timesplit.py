"""Which snippets of a video dataset train and which are held out: by time, in contiguous chunks.

Neighbouring video frames are near copies, so a random split would test on frames the networks trained on.
Each recording's snippets (in time order) are cut into chunks of `chunk` snippets; of all chunks, in
recording order, round(share x count) (at least one when share > 0) evenly spaced ones are held out: chunk
floor((j + 1/2) count / held) for j = 0, 1, ... Training snippets that share a frame with a held-out snippet
(the 2 x step snippets either side of a held-out chunk) are dropped, and so are those whose frames come within
one step of a test frame. Everything depends only on the counts: the same video splits the same way.
"""
from __future__ import annotations

import math

import numpy as np


def heldout_chunks(snippets: list[int], chunk: int, share: float) -> list[np.ndarray]:
    """Per recording, (n_r,) bool: whether each of its n_r snippets lies in a held-out chunk."""
    chunks = [math.ceil(n / chunk) for n in snippets]
    total = sum(chunks)
    held = 0 if share <= 0 or total == 0 else max(1, round(total * share))
    picked = {int((j + 0.5) * total / held) for j in range(held)}
    out, first = [], 0
    for n, count in zip(snippets, chunks):
        local = np.array([first + k in picked for k in range(count)], bool)
        out.append(np.repeat(local, chunk)[:n] if count else np.zeros(0, bool))
        first += count
    return out


def near(marked: np.ndarray, before: int, after: int) -> np.ndarray:
    """(n,) bool: snippets k with a marked snippet k' in [k - before, k + after] (a dilation of `marked`)."""
    n = len(marked)
    out = np.zeros(n, bool)
    for k in np.nonzero(marked)[0]:
        out[max(0, k - after):min(n, k + before + 1)] = True
    return out


def near_test_frames(n: int, step: int, positions: list[int]) -> np.ndarray:
    """(n,) bool: snippets of a recording whose frames (positions k, k + step, k + 2 step) come within `step`
    positions of one of the test frames at `positions` (frame positions in the recording's scanned frames)."""
    out = np.zeros(n, bool)
    for q in positions:  # the snippet spans [k, k + 2 step]; it nears q when that meets [q - step, q + step]
        out[max(0, q - 3 * step):max(0, min(n, q + step + 1))] = True
    return out


def runs(positions: list[tuple[int, int]]) -> list[int]:
    """Lengths of the runs of consecutive snippets in `positions` [(recording, snippet index), ...] (in order): a
    run breaks where the recording changes or a snippet between two was left out."""
    lengths: list[int] = []
    for i, (rec, k) in enumerate(positions):
        if i and positions[i - 1] == (rec, k - 1):
            lengths[-1] += 1
        else:
            lengths.append(1)
    return lengths
