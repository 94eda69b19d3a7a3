"""``carpalspec power``: power and subjects needed of the group tests, simulated from a study's gps.csv."""

from __future__ import annotations

import sys

from .._files import marked_synthetic, write_table
from ..stats.power import METHODS, N_NEEDED_MAX, SIMULATIONS, SIZES, cell_power
from .driver import _refuse_output, _say, _usage_error
from .options import (
    INPUT,
    MAX_EIGENPAIRS,
    MAX_PERMUTATIONS,
    _at_least,
    _effect,
    _size_list,
    add_output,
    bone_value,
    default_of,
    side_value,
)


def run(args) -> int:
    from ..study.gps_table import read_gps_table

    bone, side = args.bone, args.side  # canonical names: the parser's types
    out = _refuse_output("-o", args.output, [args.gps], folder=True)
    try:
        table, synthetic = read_gps_table(args.gps)
    except ValueError as exc:
        _usage_error(str(exc))
    with marked_synthetic(synthetic):  # power of phantoms says so in every file
        return _simulate(args, table, bone, side, out, synthetic)


def _simulate(args, table, bone: str, side: str, out, synthetic: bool) -> int:
    from ..viz.curves import plot_power

    simulations = args.simulations or SIMULATIONS[args.method]
    what = "draws of the standardised test's statistic" if args.method == "normal" else "studies by permutation"
    _say(args, f"{bone} {side}: {simulations} {what} per size")
    try:
        result = cell_power(
            table,
            bone,
            side,
            n_coordinates=args.coordinates,
            effect=args.effect,
            sizes=args.sizes,
            method=args.method,
            simulations=simulations,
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
        beyond = f"up to {max(curve.sizes)}" if args.method == "permutation" else f"up to {N_NEEDED_MAX}"
        print(
            ("SYNTHETIC data: " if synthetic else "")
            + f"{t}: power {now:.2f} at {current} per group; 80% "
            + (f"from {need} per group" if need else f"not reached {beyond} per group")
            + f" (Mahalanobis distance {curve.distance:.3g})"
        )
    return 0


def add_options(p) -> None:
    p.add_argument("gps", metavar="GPS_CSV", type=INPUT, help="gps.csv of a study (columns bone, side, group, gps_1..)")
    p.add_argument("--bone", required=True, type=bone_value, help="e.g. scaphoid or sca")
    p.add_argument("--side", default="right", type=side_value, help="right or left, R or L (default %(default)s)")
    p.add_argument(
        "--effect",
        type=_effect,
        default=default_of(cell_power, "effect"),
        help="the effect to plan for: pc=X (X within-group SDs along the cohort's most variable direction: "
        "a Mahalanobis distance of X), g=X (every coordinate shifted by X SDs; on correlated coordinates a far "
        "larger distance), X in (0, 10], a Mahalanobis distance D in (0, 100] in the observed difference's "
        "direction, or 'observed' (post hoc: restates the p, not for planning) (default %(default)s)",
    )
    p.add_argument(
        "--coordinates",
        type=_at_least(1, MAX_EIGENPAIRS),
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
        "--method",
        choices=METHODS,
        default=default_of(cell_power, "method"),
        help="normal: the standardised test under the normal model, as Table 1's power columns (the same "
        "numbers, in a second); permutation: studies drawn from that model and each test run by its "
        "permutations (minutes) (default %(default)s)",
    )
    p.add_argument(
        "--simulations",
        type=_at_least(20, MAX_PERMUTATIONS),
        default=None,
        help=f"draws per size, >= 20 (default: {SIMULATIONS['normal']} under the normal model, power to "
        f"+-0.006; {SIMULATIONS['permutation']} studies by permutation, to +-0.03)",
    )
    p.add_argument("--seed", type=_at_least(0), default=default_of(cell_power, "seed"), help="(default %(default)s)")
    add_output(p, "power", folder=True, what="power.csv and power.png")
    p.set_defaults(func=run)
