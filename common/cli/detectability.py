"""``mts detectability``: check Theorem homogeneous (eq_supermartingale) for given numbers.

Prints this project's exact check of the theorem (a sufficient condition: "not certified" does not mean
undetectable) and, at p_f = 0, the paper's Corollary no false alarm beside it, each labelled: the corollary's
proof uses a wrong right-hand side of eq_supermartingale (docs/modelling.md), so it can claim detectability where
the exact check fails."""

from __future__ import annotations

import argparse
import json

from common.errors import ConfigError
from common.model.detection import detectability


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("detectability", help="check the detectability theorem", description=__doc__)
    parser.add_argument("--pd", type=float, required=True, help="detection probability p_d")
    parser.add_argument("--pf", type=float, required=True, help="false-alarm probability p_f")
    parser.add_argument("--lam", type=int, required=True, help="coverage count lambda of searched cells")
    parser.add_argument("--cells", type=int, required=True, help="number of covered cells C")
    parser.add_argument("--rho", type=float, required=True, help="lower bound rho on covering the target")
    parser.add_argument("--alpha", type=float, required=True, help="detection threshold alpha")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.set_defaults(handler=main)


def _check(args) -> None:
    for name in ("pd", "pf"):
        value = getattr(args, name)
        if not 0.0 <= value <= 1.0:
            raise ConfigError(f"invalid --{name} {value}: must be in [0, 1]")
    if not 0.0 < args.rho <= 1.0:  # Assumption homogeneous: P(target covered) >= rho > 0
        raise ConfigError(f"invalid --rho {args.rho}: must be in (0, 1]")
    if not args.pf < args.pd:
        raise ConfigError(f"invalid --pf {args.pf}: must be below --pd ({args.pd})")
    if args.lam < 1:
        raise ConfigError(f"invalid --lam {args.lam}: must be an integer >= 1")
    if args.cells < 1:
        raise ConfigError(f"invalid --cells {args.cells}: must be an integer >= 1")
    if not 0.0 < args.alpha < 1.0:
        raise ConfigError(f"invalid --alpha {args.alpha}: must be in (0, 1)")


def main(args: argparse.Namespace) -> int:
    _check(args)
    result = detectability(pd=args.pd, pf=args.pf, lam=args.lam, cells=args.cells, rho=args.rho, alpha=args.alpha)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"delta with h(delta) = alpha:        {result['delta']:.6g}")
    print(f"lower bound (1-d)pf^l/(d pd^l+...):  {result['lower']:.6g}")
    print(f"rho / C:                            {result['ratio']:.6g}")
    print(f"upper bound rho d(1-pf)^l/(...):    {result['upper']:.6g}")
    print(f"eq_supermartingale holds:           {result['holds']}")
    print(f"alpha >= h(rho/C) = {result['h_ratio']:.4g}:        {result['alpha_ok']}")
    print(f"exact check (this project):         {'detectable' if result['detectable'] else 'not certified'} "
          "(Theorem homogeneous, sufficient only)")
    if args.pf == 0.0:
        print(f"paper's claim (Corollary, p_f = 0): {'detectable' if result['corollary'] else 'no claim'} "
              "(its proof is wrong: docs/modelling.md)")
    return 0
