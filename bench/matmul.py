"""The fp32 matrix-multiply rate of this machine: the denominator of model FLOP utilisation."""
import torch

from bench.common import peak_rss_mib, seconds_per_call


def run(n: int = 2048) -> dict:
    a, b = torch.randn(n, n), torch.randn(n, n)
    seconds = seconds_per_call(lambda: a @ b, warmup=2, repeats=7)
    return {"gflops_fp32": 2 * n ** 3 / seconds / 1e9, "size": n, "threads": torch.get_num_threads(),
            "peak_rss_mib": peak_rss_mib()}
