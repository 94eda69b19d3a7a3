"""``carpalspec power``: power and subjects needed of the group tests, simulated from a study's gps.csv."""

from __future__ import annotations

import sys

from .._files import write_table
from ..stats.power import SIZES, cell_power
from .driver import _refuse_output, _say, _usage_error
from .options import _at_least, _effect, _size_list, add_output, default_of


def run(args) -> int:
    import pandas as pd

    from ..study.cohort import CohortError, canonical_bone, canonical_side
    from ..viz.curves import plot_power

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
    _say(args, f"{bone} {side}: simulating {args.simulations} studies per size")
    try:
        result = cell_power(
            table,
            bone,
            side,
            n_coordinates=args.coordinates,
            effect=args.effect,
            sizes=args.sizes,
            simulations=args.simulations,
            seed=args.seed,
            on_size=lambda m: _say(args, f"  {m} subjects per group"),
        )
    except ValueError as exc:
        _usage_error(f"{args.gps}: {exc}")
    names, curve, current = result.names, result.curve, result.current
    if args.effect == "observed":
        print("carpalspec: power at the observed difference ('observed power') only restates the p and is "
              "inflated by chance; plan with a stated effect (--effect g=0.5)", file=sys.stderr)  # fmt: skip
    write_table(out / "power.csv", result.table())
    plot_power(curve, out / "power.png", current=current, title=f"{bone} {side}: power of {names[0]} vs {names[1]}")
    for t in curve.power:
        now = curve.power[t][curve.sizes.index(current)]
        need = curve.needed[t]
        print(
            f"{t}: power {now:.2f} at {current} per group; 80% "
            + (f"from {need} per group" if need else f"not reached up to {max(curve.sizes)} per group")
        )
    return 0


def add_parser(sub, common) -> None:
    p = sub.add_parser(
        "power", parents=[common], help="power and subjects needed of the group tests, simulated from a study's gps.csv"
    )
    p.add_argument("gps", metavar="GPS_CSV", help="gps.csv of a study (columns bone, side, group, gps_1..)")
    p.add_argument("--bone", required=True, help="e.g. scaphoid or sca")
    p.add_argument("--side", default="right", help="right or left (default %(default)s)")
    p.add_argument(
        "--effect",
        type=_effect,
        default=default_of(cell_power, "effect"),
        help="the effect to plan for: g=X (every coordinate shifted by X within-group SDs, X in (0, 10]), "
        "a Mahalanobis distance D in (0, 100] in the observed difference's direction, or 'observed' "
        "(post hoc: restates the p, not for planning) (default %(default)s)",
    )
    p.add_argument(
        "--coordinates",
        type=_at_least(1),
        default=default_of(cell_power, "n_coordinates"),
        help="GPS coordinates tested (default %(default)s)",
    )
    p.add_argument(
        "--sizes",
        type=_size_list,
        default=SIZES,
        help="subjects per group to simulate, each in [3, 10000] (default "
        + ",".join(map(str, SIZES))
        + "; the current n is added)",
    )
    p.add_argument(
        "--simulations",
        type=_at_least(20),
        default=default_of(cell_power, "simulations"),
        help="simulated studies per size, >= 20 (default %(default)s: power to +-0.03)",
    )
    p.add_argument("--seed", type=_at_least(0), default=default_of(cell_power, "seed"), help="(default %(default)s)")
    add_output(p, "power", folder=True, what="power.csv and power.png")
    p.set_defaults(func=run)
