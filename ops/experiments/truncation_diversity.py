"""How many distinct parents survive one resampling step: systematic vs H-truncated (issue 5).

Weights are log-normal (log-weight standard deviation sigma), 2,000 draws per row, seeded.
Run: NUMBA_CACHE_DIR=.venv/numba-cache .venv/bin/python ops/experiments/truncation_diversity.py
"""

import numpy as np

from slamcore.engine.resampling import systematic_resample
from slamcore.engine.truncated_resampling import TruncatedResampler, truncation_head


def main() -> None:
    rng = np.random.default_rng(0)
    corrected, faithful = TruncatedResampler("corrected"), TruncatedResampler("faithful")
    print(
        "| log-weight sd | N | head B+1 | systematic | truncated | truncated_faithful "
        "| faithful keeps ranks 4..B |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for sigma in (0.5, 1.0, 2.0):
        for n in (15, 30):
            rows = {"systematic": [], "truncated": [], "faithful": [], "head": [], "kept": []}
            for _ in range(2000):
                w = np.exp(rng.normal(0.0, sigma, n))
                w /= w.sum()
                rows["systematic"].append(len(np.unique(systematic_resample(w, rng))))
                rows["truncated"].append(len(np.unique(corrected(w, rng))))
                parents = faithful(w, rng)
                rows["faithful"].append(len(np.unique(parents)))
                order, head_end = truncation_head(w)
                rows["head"].append(head_end + 1)
                middle = order[3 : head_end + 1]
                if middle.size:
                    rows["kept"].append(np.mean(np.isin(middle, parents)))
            kept = np.mean(rows["kept"]) * 100 if rows["kept"] else float("nan")
            means = [np.mean(rows[k]) for k in ("head", "systematic", "truncated", "faithful")]
            cells = " | ".join(f"{m:.1f}" for m in means)
            print(f"| {sigma} | {n} | {cells} | {kept:.0f} % |")


if __name__ == "__main__":
    main()
