"""Fit the predictive policy's hazard model (`planner.tracking.predict.hazard`) on the benchmark's tuning seeds and
write it to datasets/models/hazard.json (the held-out seeds are never read).

    .venv/bin/python benchmarks/fit_hazard.py [--seeds 0-19] [--ahead 10] [--out PATH]

Prints the samples, the fit's log loss, and a two-fold check (even seeds → odd and back): the log
loss and the ranking AUC on the fold not fitted.
"""

from __future__ import annotations

import argparse
import datetime
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from planner.io.benchmark_scenes import SEEDS, benchmark_sequence, held_out  # noqa: E402
from planner.tracking.predict.hazard import SHIPPED_MODEL, fit_hazard, hazard_labels, sequence_features  # noqa: E402

FOLDER = Path(__file__).resolve().parent.parent / "datasets" / "benchmark"


def samples(seed: int, ahead: int) -> tuple[np.ndarray, np.ndarray]:
    """The free reachable (frame, view) pairs of a seed: features (S, F), labels (S,)."""
    frames, occupancy, _ = benchmark_sequence(FOLDER, seed)
    assert occupancy.watch is not None
    features, occluded = sequence_features(frames, occupancy.watch)
    labels = hazard_labels(occluded, ahead)
    free = ~occluded & np.asarray(frames.frames[0].kinematics.reachable, dtype=bool)[None, :]
    return features[free], labels[free]


def log_loss(p: np.ndarray, y: np.ndarray) -> float:
    p = np.clip(p, 1e-12, 1 - 1e-12)
    return float(-np.mean(y * np.log(p) + (1 - y) * np.log(1 - p)))


def auc(p: np.ndarray, y: np.ndarray) -> float:
    """The probability that a positive ranks above a negative (ties half)."""
    from scipy.stats import rankdata

    ranks = rankdata(p)
    positives = y.astype(bool)
    n_pos, n_neg = positives.sum(), (~positives).sum()
    return float((ranks[positives].sum() - n_pos * (n_pos + 1) / 2) / max(n_pos * n_neg, 1))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", default=None, help="tuning seeds, e.g. 0-19 or 0,2,4 (default: all tuning seeds)")
    parser.add_argument("--ahead", type=int, default=10, help="frames the label looks ahead (default 10)")
    parser.add_argument("--out", default=str(SHIPPED_MODEL))
    args = parser.parse_args()
    if args.seeds:
        seeds = []
        for part in args.seeds.split(","):
            lo, _, hi = part.partition("-")
            seeds += list(range(int(lo), int(hi or lo) + 1))
    else:
        seeds = [s for s in SEEDS if not held_out(s)]
    if any(held_out(s) for s in seeds):
        print("fit_hazard: the held-out seeds are never fitted on", file=sys.stderr)
        return 2
    per_seed = {seed: samples(seed, args.ahead) for seed in seeds}
    x = np.concatenate([per_seed[s][0] for s in seeds])
    y = np.concatenate([per_seed[s][1] for s in seeds])
    print(f"{len(y)} free (frame, view) samples from seeds {seeds[0]}–{seeds[-1]}, {100 * y.mean():.1f} % positive")
    for name, fit_on in (("even → odd", 0), ("odd → even", 1)):
        train = [s for s in seeds if s % 2 == fit_on]
        test = [s for s in seeds if s % 2 != fit_on]
        if not train or not test:
            continue
        model = fit_hazard(
            np.concatenate([per_seed[s][0] for s in train]), np.concatenate([per_seed[s][1] for s in train]), args.ahead
        )
        xt, yt = np.concatenate([per_seed[s][0] for s in test]), np.concatenate([per_seed[s][1] for s in test])
        p = model.probabilities(xt)
        constant = log_loss(np.full(len(yt), yt.mean()), yt)
        print(f"  {name}: log loss {log_loss(p, yt):.4f} (constant rate {constant:.4f}), AUC {auc(p, yt):.3f}")
    provenance = {
        "made_by": "benchmarks/fit_hazard.py (planner.tracking.predict.hazard.fit_hazard: "
        "logistic regression, L2 1e-3)",
        "data": f"dnbv track --benchmark sequences, tuning seeds {', '.join(map(str, seeds))} (held-out not read)",
        "samples": int(len(y)),
        "positive_fraction": round(float(y.mean()), 5),
        "fitted": datetime.date.today().isoformat(),
    }
    model = fit_hazard(x, y, args.ahead, provenance=provenance)
    p = model.probabilities(x)
    print(f"fit on all: log loss {log_loss(p, y):.4f}, AUC {auc(p, y):.3f}")
    for name, w in zip(model.to_json()["features"], model.weights, strict=True):
        print(f"  {name:<20} {w:+.3f}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(model.to_json(), indent=1) + "\n")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
