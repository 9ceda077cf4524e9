"""``mts build-kernels``: compile the kernels ahead of time for this machine (see common/kernels/compiled.py).

Once per machine and kernel source, about 20 s; ``bash scripts/setup.sh`` and
``mts run`` do it too. Every process then loads the build in a millisecond
instead of importing numba and loading its cache (about 0.8 s of CPU each).
``--portable``: the builds for the x86-64 levels (v3, v2), which load where numba
is not installed (the docker image's builder stage makes them).
"""

from __future__ import annotations

import argparse

from common.kernels import compiled


def add_parser(subparsers) -> None:
    parser = subparsers.add_parser("build-kernels", help="compile the kernels ahead of time for this machine",
                                   description=__doc__)
    parser.add_argument("--quiet", action="store_true", help="print nothing but errors")
    parser.add_argument("--portable", action="store_true",
                        help=f"build for the x86-64 levels {', '.join(compiled.PORTABLE_CPUS)}, not for this CPU")
    parser.set_defaults(handler=main)


def main(args: argparse.Namespace) -> int:
    for cpu in compiled.PORTABLE_CPUS if args.portable else ["host"]:
        path = compiled.build(quiet=args.quiet, cpu=cpu)
        if not args.quiet:
            print(f"ahead-of-time kernels for {'this machine' if cpu == 'host' else cpu}: {path}")
    return 0
