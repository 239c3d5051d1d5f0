"""``python -m splatblox_ros.tools.compile_kernels``: compile the numba CPU kernels once, into
numba's on-disk cache, so the first scan a node maps is not also a 20-30 s compile.

``make setup`` runs it. It drives one short closed-loop trial (S4, ours_all, reduced sensors, 1.5
simulated seconds, each GSplat update at its full iteration count) through the colour segmenter, the
GSplat spawn, sampling and rasterizer kernels, then CLIPSeg's arg-max kernel; what it prints is the wall time, which is mostly
compilation on a fresh checkout and about a second once the cache exists.
"""

from __future__ import annotations

import sys
import time
from dataclasses import replace


def main(argv: list[str] | None = None) -> int:
    from splatblox_ros.navbench.config import BenchConfig, MethodConfig, TimingConfig, TrialConfig  # noqa: PLC0415 - torch
    from splatblox_ros.navbench.runner import make_trial, run_trial  # noqa: PLC0415 - torch

    t0 = time.perf_counter()
    cfg = BenchConfig(timing=TimingConfig(lidar_columns=512, camera_width=160, camera_height=120),
                      method=MethodConfig(gsplat_budget="iterations"))
    cfg = replace(cfg, trial=TrialConfig(time_limit_s=1.5, time_per_metre=0.0))
    trial = make_trial("S4", 0, "ours_all", cfg)
    run_trial(trial)
    updates = len(trial.method.updates)
    if updates == 0:
        print("splatblox compile_kernels: no GSplat update ran: the kernels were not compiled", file=sys.stderr)
        return 1
    # The CLIPSeg segmenter's arg-max kernel (the trial above runs the colour backend, not CLIPSeg).
    import torch  # noqa: PLC0415

    from splatblox_ros.core.segmentation.clipseg import _best_prompt_class  # noqa: PLC0415

    _best_prompt_class(torch.zeros((2, 2, 2), dtype=torch.float32), torch.zeros(2, dtype=torch.int64), 0.0)
    print(f"splatblox compile_kernels: {updates} GSplat updates in {time.perf_counter() - t0:.1f} s (numba cache ready)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
