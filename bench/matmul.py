"""The peak fp32 matrix-multiply rate of this machine (its fastest of 15 calls, so that a noisy moment of a
shared machine cannot lower it): the denominator of model FLOP utilisation."""
import torch

from bench.common import fastest_seconds, peak_rss_mib


def run(n: int = 2048) -> dict:
    a, b = torch.randn(n, n), torch.randn(n, n)
    seconds = fastest_seconds(lambda: a @ b)
    return {"gflops_fp32": 2 * n ** 3 / seconds / 1e9, "size": n, "threads": torch.get_num_threads(),
            "peak_rss_mib": peak_rss_mib()}
