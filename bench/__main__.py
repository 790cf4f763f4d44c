"""Run every benchmark in this folder: ``python -m bench [NAME ...]``.

Each benchmark is a module ``bench/<name>.py`` with a ``main() -> None`` that prints its figures and writes
``bench/results/<name>.json``. Benchmarks measure side by side in one run and report medians and ratios,
because these machines are shared and noisy.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    here = Path(__file__).parent
    names = argv or sorted(m.name for m in pkgutil.iter_modules([str(here)]) if not m.name.startswith("_"))
    for name in names:
        print(f"== bench.{name} ==", flush=True)
        importlib.import_module(f"bench.{name}").main()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
