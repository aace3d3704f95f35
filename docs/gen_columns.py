"""Write the column tables of docs/results.md from the column contract (run/columns.py).

    python docs/gen_columns.py           # rewrite the tables in place
    python docs/gen_columns.py --check   # exit 1 if the page is stale

Each table sits between a pair of markers, so the prose around it is left as written:

    <!-- columns:summary -->  ...  <!-- /columns:summary -->
    <!-- columns:history -->  ...  <!-- /columns:history -->
    <!-- columns:vehicles -->  ...  <!-- /columns:vehicles -->
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

PAGE = Path(__file__).resolve().parent / "results.md"
KINDS = ("summary", "history", "vehicles")


def generated(text: str) -> str:
    """``text`` with every marked table replaced by the contract's."""
    from vpbi_cli.run.columns import markdown_table

    for kind in KINDS:
        begin, end = f"<!-- columns:{kind} -->", f"<!-- /columns:{kind} -->"
        pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
        if len(pattern.findall(text)) != 1:
            raise SystemExit(f"{PAGE}: expected one {begin} ... {end} pair")
        table = f"{begin}\n{markdown_table(kind)}\n{end}"
        text = pattern.sub(lambda _m: table, text)
    return text


def main(argv: list) -> int:
    old = PAGE.read_text(encoding="utf-8")
    new = generated(old)
    if "--check" in argv:
        if new != old:
            print(f"{PAGE} is stale: run python docs/gen_columns.py", file=sys.stderr)
            return 1
        return 0
    if new != old:
        PAGE.write_text(new, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
