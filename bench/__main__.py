"""`make bench`: run every benchmark in its own process (so each peak memory is its own), then write
reports/bench.json and print a readable summary. Figures are compared as ratios within this one run.
"""
from __future__ import annotations

import json
import platform
from pathlib import Path

import torch

from bench.common import run_in_subprocess

# (module, argument of its run()); each runs in a fresh process.
BENCHMARKS = (("matmul", None), ("train_steps", "supervised"), ("train_steps", "bootstrap"),
              ("train_steps", "selfsup"), ("networks", None), ("view_synthesis", None), ("render", None),
              ("evaluation", None), ("loaded", None), ("predict", None),
              ("video_prepare", None))
OUT = Path("reports/bench.json")
BOOTSTRAP_NETWORKS = ("dispnet_train", "dispnet_teacher", "adapnet_train", "adapnet_teacher", "posenet_train")


def _machine() -> dict:
    return {"cpu": platform.processor() or platform.machine(), "cores": torch.get_num_threads(),
            "python": platform.python_version(), "torch": torch.__version__, "platform": platform.platform(),
            "cuda": torch.cuda.get_device_name() if torch.cuda.is_available() else None}


def main() -> None:
    results = {"machine": _machine()}
    for name, arg in BENCHMARKS:
        print(f"running bench/{name}.py {arg or ''}...", flush=True)
        result = run_in_subprocess(name, arg)
        if arg is None:
            results[name] = result
        else:
            results.setdefault(name, {})[arg] = result
    peak = results["matmul"]["gflops_fp32"]
    for step in results["train_steps"].values():
        step["mfu"] = step["gflop_per_step"] / step["seconds_per_step"] / peak
    for net in results["networks"]["networks"].values():
        net["mfu"] = net["gflop"] / net["seconds"] / peak
    nets = results["networks"]["networks"]
    boot = results["train_steps"]["bootstrap"]
    # The same networks timed one by one in their own process, at another moment of a shared machine: beside the
    # side-by-side ratio that train_steps measured, not instead of it.
    boot["networks_alone_seconds"] = sum(nets[name]["seconds"] for name in BOOTSTRAP_NETWORKS)
    vs = results["view_synthesis"]
    vs["speedup"] = vs["reference_seconds"] / vs["fast_seconds"]
    vs["torch_path_speedup"] = vs["reference_seconds"] / vs["torch_path_seconds"]
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(results, indent=2) + "\n")
    print(summary(results))


def summary(r: dict) -> str:
    lines = [f"machine: {r['machine']['cpu']}, {r['machine']['cores']} threads, torch {r['machine']['torch']}",
             f"fp32 matmul: {r['matmul']['gflops_fp32']:.1f} GFLOP/s"]
    for name, s in r["train_steps"].items():
        lines.append(f"{name:>12} step: {s['items_per_second']:.2f} {s['unit']}/s, "
                     f"{s['gflop_per_step']:.2f} GFLOP/step, MFU {s['mfu']:.2f}, peak RSS {s['peak_rss_mib']:.0f} MiB")
    nets = r["networks"]
    lines.append(f"networks alone ({nets['batch']}): " + ", ".join(
        f"{name} {n['seconds'] * 1e3:.0f} ms MFU {n['mfu']:.2f}" for name, n in nets["networks"].items()))
    boot = r["train_steps"]["bootstrap"]
    lines.append(f"bootstrapped step {boot['seconds_per_step'] * 1e3:.0f} ms = {boot['step_over_networks']:.2f}x "
                 f"its networks' {boot['networks_seconds'] * 1e3:.0f} ms, timed in turns (one by one in their own "
                 f"process: {boot['networks_alone_seconds'] * 1e3:.0f} ms)")
    vs = r["view_synthesis"]
    lines.append(f"view synthesis: fast {vs['fast_seconds'] * 1e3:.1f} ms ({vs['fast_path']}), torch path "
                 f"{vs['torch_path_seconds'] * 1e3:.1f} ms, reference {vs['reference_seconds'] * 1e3:.1f} ms per "
                 f"snippet batch ({vs['speedup']:.2f}x and {vs['torch_path_speedup']:.2f}x the reference)")
    lines.append(f"renderer: {r['render']['fps']:.1f} frames/s at 416x128 (slowest world; CPU-time rate {r['render']['cpu_fps']:.1f})")
    vp = r["video_prepare"]
    lines.append(f"prepare of a {vp['source_size'][1]}x{vp['source_size'][0]} video at {vp['size'][1]}x{vp['size'][0]}: "
                 f"{vp['fps']:.1f} decoded frames/s (scan {vp['scan_fps']:.1f}, writing {vp['write_fps']:.1f}; "
                 f"decoding alone {vp['decode_fps']:.1f})")
    ev = r["evaluation"]
    lines.append(f"evaluation: class IoU {ev['iou_ms_per_image']:.1f} ms per {ev['iou_resolution']} image on one "
                 f"thread vs cityscapesscripts' numpy path {ev['cityscapes_ms_per_image']:.1f} ms "
                 f"({ev['iou_speedup_vs_cityscapes']:.2f}x; {ev['iou_ms_per_image_default_threads']:.1f} ms on "
                 f"{ev['threads']} threads); depth {ev['depth_images_per_second']:.0f} img/s")
    ld = r["loaded"]
    step = {name: ld[name]["seconds_per_step"] for name in ("quiet", "loaded", "loaded_1_thread", "loaded_2_threads")}
    lines.append(f"beside one busy process ({ld['competitor']}): bootstrapped step {step['loaded']:.2f} s on "
                 f"{ld['loaded']['threads']} thread(s) chosen by the loop vs {step['quiet']:.2f} s alone on "
                 f"{ld['quiet']['threads']} (slowdown {ld['slowdown']:.2f}x); forced 1 thread "
                 f"{step['loaded_1_thread']:.2f} s, forced 2 threads {step['loaded_2_threads']:.2f} s")
    pr = r["predict"]
    lines.append("predict (python -m bss.predict, end to end, CPU): " + ", ".join(
        f"{pr[k]['fps']:.2f} frames/s at {pr[k]['width']}x{pr[k]['height']} ({k}, widths {pr[k]['dispnet_width']:g}/"
        f"{pr[k]['adapnet_width']:g})" for k in ("default", "paper")))
    lines.append(f"written to {OUT}")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
