"""``python -m platform.dataset build --n 100000``: the ComplexPeg-Hole table (parquet).

Optionally exports meshes of the first objects for other simulators (--export N --format obj|glb).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from platform.config import REPO_ROOT

DEFAULT_PATH = REPO_ROOT / "reports" / "dataset" / "complex_peg_hole.parquet"
# The dataset card (README.md by hand, the figures from `card`): logged with every ComplexPeg-Hole run.
CARD_FILES = [DEFAULT_PATH.parent / name for name in ("README.md", "coverage.png", "contact_sheet.png")]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    build = commands.add_parser("build", help="write the dataset table")
    build.add_argument("--n", type=int, default=100_000, help="number of objects")
    build.add_argument("--seed", type=int, default=0)
    build.add_argument("--out", type=Path, default=DEFAULT_PATH)
    build.add_argument("--export", type=int, default=0, help="also export meshes of the first N objects")
    build.add_argument("--format", choices=("obj", "glb"), default="obj")
    card = commands.add_parser("card", help="write the dataset card's figures (coverage, contact sheet)")
    card.add_argument("--n", type=int, default=100_000)
    card.add_argument("--seed", type=int, default=0)
    card.add_argument("--per-tier", type=int, default=4, help="rendered objects per tier")
    card.add_argument("--out", type=Path, default=DEFAULT_PATH.parent)
    args = parser.parse_args(argv)
    if args.n < 1:
        parser.error("--n must be at least 1")
    if args.command == "card":
        from platform.tasks.complex_peg_hole.card import write_card

        for path in write_card(args.out, args.n, args.per_tier, args.seed):
            print(f"wrote {path}")
        return

    from platform.tasks.complex_peg_hole.dataset import build_table, export_meshes

    start = time.perf_counter()
    table = build_table(args.n, args.seed)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    table.to_parquet(args.out, index=False)
    print(f"wrote {len(table)} objects to {args.out} in {time.perf_counter() - start:.1f} s")
    if args.export:
        start = time.perf_counter()
        folder = args.out.parent / "meshes"
        for _, row in table.head(args.export).iterrows():
            export_meshes(row, folder, args.format)
        print(f"exported meshes of {min(args.export, len(table))} objects to {folder} "
              f"({(time.perf_counter() - start) / min(args.export, len(table)):.2f} s per object)")


if __name__ == "__main__":
    main()
