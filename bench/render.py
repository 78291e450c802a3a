"""Renderer throughput at 416x128 (the paper's KITTI resolution) for each rendered world, and peak RSS.

    .venv/bin/python -m bench.render     (or all benchmarks: make bench)
"""
from __future__ import annotations

import time

from bench.common import peak_rss_mib
from bss.data.synthetic import OUTDOOR, WORLDS, WorldSpec, render_item

HEIGHT, WIDTH = 128, 416


def run(frames: int = 24) -> dict:
    """Frames/s of render_item per world (median over distinct frames: robust to a shared machine).

    Outdoor worlds render consecutive frames of a drive (odom_09), indoor ones 3-frame snippets. `fps_*` is
    wall-clock; `cpu_fps_*` divides by this process's CPU time, which other jobs on the machine do not inflate
    (the renderer is single-threaded numpy).
    """
    out = {"height": HEIGHT, "width": WIDTH}
    for world in WORLDS:
        spec = WorldSpec(world, 0, HEIGHT, WIDTH)
        if world in OUTDOOR:
            refs, per_item = [("odom_09", "sequence", i) for i in range(frames + 1)], 1
        else:
            refs, per_item = [("snippets", "snippets", i) for i in range(frames // 3 + 1)], 3
        render_item(spec, refs[0])  # world construction and caches are not what is measured
        times, cpu = [], []
        for ref in refs[1:]:
            start, start_cpu = time.perf_counter(), time.process_time()
            render_item(spec, ref)
            times.append((time.perf_counter() - start) / per_item)
            cpu.append((time.process_time() - start_cpu) / per_item)
        out[f"fps_{world}"] = round(1.0 / sorted(times)[len(times) // 2], 1)
        out[f"cpu_fps_{world}"] = round(1.0 / sorted(cpu)[len(cpu) // 2], 1)
    out["fps"] = min(out[f"fps_{w}"] for w in WORLDS)
    out["cpu_fps"] = min(out[f"cpu_fps_{w}"] for w in WORLDS)
    out["peak_rss_mib"] = round(peak_rss_mib(), 1)
    return out


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key}: {value}")
