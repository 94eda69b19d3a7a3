"""``carpalspec power``: power and subjects needed of the group tests, simulated from a study's gps.csv."""

from __future__ import annotations

from .._files import write_csv
from .driver import _refuse_output, _say, _usage_error
from .options import _at_least, _effect, _size_list


def run(args) -> int:
    import pandas as pd

    from ..stats.power import cell_model, mahalanobis, power_curve
    from ..study.cohort import CohortError, canonical_bone, canonical_side
    from ..tables import gps_matrix, records
    from ..viz.plots import plot_power

    try:
        bone, side = canonical_bone(args.bone), canonical_side(args.side)
    except CohortError as exc:
        _usage_error(str(exc))
    out = _refuse_output("-o", args.output, [args.gps], folder=True)
    try:
        table = pd.read_csv(args.gps, dtype={"subject": str}, keep_default_na=False, na_values=[""])
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        _usage_error(f"{args.gps}: not a readable CSV ({exc})")
    missing = [c for c in ("bone", "side", "group", "gps_1") if c not in table.columns]
    if missing:
        _usage_error(f"{args.gps}: needs the columns of a study's gps.csv (missing {', '.join(missing)})")
    rows = [r for r in records(table) if r["bone"] == bone and r["side"] == side]
    names = list(dict.fromkeys(r["group"] for r in rows))
    if len(names) != 2:
        _usage_error(
            f"{args.gps}: {bone} {side} has {len(names)} groups ({', '.join(names) or 'none'}); power compares two"
        )
    groups = [[r for r in rows if r["group"] == g] for g in names]
    n = min(args.coordinates, sum(c.startswith("gps_") and c[4:].isdigit() for c in table.columns))
    X, Y = (gps_matrix(g, "gps", n) for g in groups)
    if min(len(X), len(Y)) < 2:
        _usage_error(f"{bone} {side}: each group needs >= 2 subjects, has {len(X)} and {len(Y)}")
    delta, covariance = cell_model(X, Y)
    if args.effect != "observed":
        delta = delta * args.effect / mahalanobis(delta, covariance)
    current = min(len(X), len(Y))
    sizes = tuple(sorted(set(args.sizes) | {current}))
    _say(
        args,
        f"{bone} {side}: {names[0]} {len(X)} vs {names[1]} {len(Y)} subjects, {n} coordinates; "
        f"simulating {args.simulations} studies per size",
    )
    curve = power_curve(
        delta,
        covariance,
        sizes,
        simulations=args.simulations,
        seed=args.seed,
        on_size=lambda m: _say(args, f"  {m} subjects per group"),
    )
    rows_out = [
        {
            "bone": bone,
            "side": side,
            "test": t,
            "n_per_group": m,
            "power": pw,
            "stderr": se,
            "mahalanobis": curve.distance,
            "n_coordinates": n,
            "simulations": args.simulations,
        }
        for t in curve.power
        for m, pw, se in zip(sizes, curve.power[t], curve.stderr[t])
    ]
    write_csv(out / "power.csv", rows_out)
    plot_power(curve, out / "power.png", current=current, title=f"{bone} {side}: power of {names[0]} vs {names[1]}")
    for t in curve.power:
        now = curve.power[t][sizes.index(current)]
        need = curve.needed[t]
        print(
            f"{t}: power {now:.2f} at {current} per group; 80% "
            + (f"from {need} per group" if need else f"not reached up to {max(sizes)} per group")
        )
    return 0


def add_parser(sub, common) -> None:
    p = sub.add_parser(
        "power", parents=[common], help="power and subjects needed of the group tests, simulated from a study's gps.csv"
    )
    p.add_argument("gps", metavar="GPS_CSV", help="gps.csv of a study (columns bone, side, group, gps_1..)")
    p.add_argument("--bone", required=True, help="e.g. scaphoid or sca")
    p.add_argument("--side", default="right", help="right (default) or left")
    p.add_argument(
        "--effect",
        type=_effect,
        default="observed",
        help="'observed' (the observed mean difference, default) or a Mahalanobis distance D > 0 in its direction",
    )
    p.add_argument("--coordinates", type=_at_least(1), default=17, help="GPS coordinates tested (default 17)")
    p.add_argument(
        "--sizes",
        type=_size_list,
        default=(5, 10, 15, 20, 30, 40, 60),
        help="subjects per group to simulate, each in [3, 10000] (default 5,10,15,20,30,40,60; the current n is added)",
    )
    p.add_argument(
        "--simulations",
        type=_at_least(20),
        default=200,
        help="simulated studies per size, >= 20 (default 200: power to +-0.03)",
    )
    p.add_argument("--seed", type=_at_least(0), default=0)
    p.add_argument("-o", "--output", default="power", help="output folder (default power/)")
    p.set_defaults(func=run)
