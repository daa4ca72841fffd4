#!/usr/bin/env python3
"""Compares two run objects (results.json, metrics.json, replay output)
field by field: the same keys, the same strings and booleans, and every
number within a tolerance (default 1e-12; NaN equals NaN). Exits 1 on
the first difference, naming its path.

    scripts/compare-json.py out/before/results.json out/after/results.json [--tol 1e-12] [--ignore KEY ...]

--ignore KEY leaves out every field named KEY on both sides (a field that
one of the two versions does not write, for example).
"""
import json
import math
import sys


def walk(a, b, path, tol, ignore=()):
    if isinstance(a, dict) and isinstance(b, dict):
        a = {k: v for k, v in a.items() if k not in ignore}
        b = {k: v for k, v in b.items() if k not in ignore}
    if isinstance(a, dict) or isinstance(b, dict):
        if not (isinstance(a, dict) and isinstance(b, dict)) or a.keys() != b.keys():
            raise AssertionError(f"{path}: keys differ")
        for k in a:
            walk(a[k], b[k], f"{path}.{k}", tol, ignore)
    elif isinstance(a, list) or isinstance(b, list):
        if not (isinstance(a, list) and isinstance(b, list)) or len(a) != len(b):
            raise AssertionError(f"{path}: lengths differ")
        for i, (x, y) in enumerate(zip(a, b)):
            walk(x, y, f"{path}[{i}]", tol, ignore)
    elif isinstance(a, float) or isinstance(b, float):
        if a is None or b is None or isinstance(a, (str, bool)) or isinstance(b, (str, bool)):
            if a != b:
                raise AssertionError(f"{path}: {a!r} vs {b!r}")
        elif not (math.isnan(a) and math.isnan(b)) and abs(a - b) > tol:
            raise AssertionError(f"{path}: {a!r} vs {b!r}")
    elif a != b:
        raise AssertionError(f"{path}: {a!r} vs {b!r}")


def main():
    args = sys.argv[1:]
    tol = 1e-12
    if "--tol" in args:
        i = args.index("--tol")
        tol = float(args[i + 1])
        del args[i : i + 2]
    ignore = []
    while "--ignore" in args:
        i = args.index("--ignore")
        ignore.append(args[i + 1])
        del args[i : i + 2]
    if len(args) != 2:
        sys.exit(__doc__)
    with open(args[0]) as fa, open(args[1]) as fb:
        a, b = json.load(fa), json.load(fb)
    try:
        walk(a, b, "$", tol, tuple(ignore))
    except AssertionError as e:
        print(f"differ: {e}")
        sys.exit(1)
    print(f"identical within {tol:g}: {args[0]} and {args[1]}")


if __name__ == "__main__":
    main()
