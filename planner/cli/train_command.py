"""`dnbv train`: fit the weights w to the prescribed score (eqs. 13-14); --cv, --sweep."""

from __future__ import annotations

import json

import numpy as np

from planner.base.progress import ProgressBar
from planner.base.validate import cli_integer
from planner.cli.options import (
    add_reading_options,
    add_training_options,
    float_list,
    labels_argument,
    reading_argument,
    training_inputs,
)


def command_train(args) -> int:
    import time

    from planner.learning import cross_validation
    from planner.learning import weight_training as training

    alphas = training.check_alphas(float_list(args.alphas, "--alphas", 3))
    reading = reading_argument(args)
    frames, dataset_dir = training_inputs(args)
    labels, label_path = labels_argument(args, dataset_dir, required=args.labels is not None)
    lookup = labels.lookup() if labels is not None else None
    arrays = training.as_arrays(frames, args.m0, theta=reading.theta)
    start = time.perf_counter()
    fit = training.fit_weights(arrays, alphas, args.m0, args.method, seed=args.seed, reading=reading)
    fit_ms = (time.perf_counter() - start) * 1e3
    check = training.check_fit(arrays, alphas, args.m0, reading)
    same, cases = training.same_decisions(arrays, fit.weights)
    out = {
        "reading": reading.to_json(),
        "weights": fit.weights.as_dict(),
        "distance_to_paper": fit.distance_to_paper,
        "paper_ordering": training.paper_ordering(fit.weights),
        "same_decisions": same,
        "cases": cases,
        "fit": fit.to_json(),
        "fit_ms": fit_ms,
        "check": check.to_json(),
        "paper_weights": training.PAPER_WEIGHTS.as_dict(),
        "labels": str(label_path) if label_path else None,
    }
    cv = sweep = None
    if args.cv:
        cv = cross_validation.cross_validate(arrays, alphas, args.m0, lookup, reading=reading)
        out["cross_validation"] = cv.to_json()
    if args.sweep:
        start = time.perf_counter()
        with ProgressBar("α sweep") as bar:
            sweep = cross_validation.alpha_sweep(arrays, m0=args.m0, labels=lookup, progress=bar, reading=reading)
        out["alpha_sweep"] = sweep.to_json()
        out["alpha_sweep_seconds"] = time.perf_counter() - start
    if args.json:
        print(json.dumps(out))
        return 0
    w = fit.weights
    print(
        f"trained on {len(arrays)} scene(s) ({fit.n_pairs} pairs), α = {list(alphas)}, {args.method}, "
        f"reading {reading.name}: fit {reading.text}"
    )
    print(
        f"w = [nocc {w.nocc:.3f}, vis {w.vis:.3f}, dist {w.dist:.3f}, jt {w.jt:.3f}]   "
        f"paper [0.080, 0.238, 0.585, 0.096]: distance {fit.distance_to_paper:.3f}, the paper's ordering "
        f"(w_dist > w_vis > w_nocc, w_jt) {'yes' if out['paper_ordering'] else 'no'}, "
        f"the same next view as the paper's w in {same} of {cases} cases"
    )
    print(
        f"residual {fit.residual:.4g} (rms {fit.rms:.4f}), scale s = {fit.scale:.4g}, offset b = {fit.offset:.4g}; "
        f"fit {fit_ms:.2f} ms"
    )
    flat = check.to_json()["flatness"]
    print(
        f"SLSQP from {len(check.slsqp_gaps)} random starts: max |Δw| {max(check.slsqp_gaps):.1e}; "
        f"{flat['samples_within']} of {flat['samples']} random simplex samples within "
        f"{100 * check.within:g} % of the best residual: "
        + ", ".join(f"{k} {lo:.3f}–{hi:.3f}" for k, (lo, hi) in check.flat_range.items())
    )
    if cv is not None:
        j = cv.to_json()
        spread = j["weights_spread"]
        print(
            f"cross-validation, {len(cv.splits)} splits: train rms {j['train_rms_mean']:.4f}, "
            f"test rms {j['test_rms_mean']:.4f}"
            + (
                ""
                if j["test_agreement_pooled"] is None
                else f", test agreement {100 * j['test_agreement_pooled']:.1f} %"
            )
        )
        print("  weights mean ± std: " + ", ".join(f"{k} {v['mean']:.3f} ± {v['std']:.3f}" for k, v in spread.items()))
    if sweep is not None:
        per = len(sweep.best.cv.splits)
        print(
            f"α sweep ({len(sweep.rows)} combinations × {per} splits, {out['alpha_sweep_seconds']:.2f} s): chosen "
            f"{list(sweep.best.alphas)}; [0.5, 1, 2] ranks {sweep.rank_of(training.PAPER_ALPHAS)}"
        )
        order = sorted(range(len(sweep.rows)), key=lambda k: (sweep.rows[k].key(), k))
        print(f"  {'α':<16} {'jumps/split':>11} {'mean jump cm':>12} {'rise cm':>8} {'occluded':>8}  w (all scenes)")
        for k in order[:10]:
            r = sweep.rows[k]
            b = r.cv.behaviour
            move = f"{b.mean_move_cm:.1f}" if b.jumps else "-"
            rise = f"{b.mean_rise_cm:.1f}" if b.jumps else "-"
            print(
                f"  {str(list(r.alphas)):<16} {b.jumps / per:11.1f} {move:>12} {rise:>8} {b.occluded_ends / per:8.1f}  "
                f"{np.round(r.cv.full.weights.as_array(), 3).tolist()}"
            )
    return 0


def add_parser(sub) -> None:
    """Register the command's parser(s) on ``sub`` (the subcommands of `dnbv`)."""
    train = sub.add_parser("train", help="fit the weights w to the score P̃ (eq. 13-14); --cv, --sweep")
    add_training_options(train, "label file for the test agreement (optional)")
    train.add_argument("--alphas", default="0.5,1,2", help="α_s,α_d,α_θ of eq. 13, each > 0 (default the paper's)")
    train.add_argument("--method", choices=("exact", "slsqp"), default="exact", help="exact face enumeration or SLSQP")
    add_reading_options(train)
    train.add_argument("--seed", type=cli_integer, default=0, help="SLSQP's random start")
    train.add_argument("--cv", action="store_true", help="cross-validate over all C(n, n/2) splits")
    train.add_argument("--sweep", action="store_true", help="all 64 α in {0.5,1,1.5,2}³, chosen by the paper's rule")
    train.set_defaults(run=command_train)
