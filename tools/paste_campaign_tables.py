"""Replace the tables in the thesis campaign's README with the report's own (``<scenario>/tables.md``,
written by ``modbench report``), so that the README quotes the report line for line.

    python tools/paste_campaign_tables.py [reports/reference/thesis-campaign/README.md] [--scenario s2]

Each scenario's tables live in its own README section: the ``## `` heading that names its folder,
as in ``## Scenario 2 results (`s2/`)``, down to the next ``## `` heading. Within it, a README table
is matched to the report table with the same header row; a report table whose header is not in the
section is an error (add it by hand once, the script keeps it current).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

CAMPAIGN = Path(__file__).resolve().parents[1] / "reports" / "reference" / "thesis-campaign"


def markdown_tables(lines: list[str]) -> list[tuple[int, int]]:
    """The (start, end) line spans of the markdown tables in ``lines``: a header, a rule, its rows."""
    spans, index = [], 0
    while index < len(lines):
        if lines[index].startswith("|") and index + 1 < len(lines) and lines[index + 1].startswith("|---"):
            end = index + 2
            while end < len(lines) and lines[end].startswith("|"):
                end += 1
            spans.append((index, end))
            index = end
        else:
            index += 1
    return spans


def section(readme: list[str], scenario: str) -> tuple[int, int]:
    """The (start, end) lines of the README section of ``scenario``: its ``## `` heading, which names
    the folder as `` (`s2/`)``, down to the next ``## `` heading."""
    marker = f"(`{scenario}/`)"
    starts = [i for i, line in enumerate(readme) if line.startswith("## ") and marker in line]
    if len(starts) != 1:
        raise SystemExit(f"error: the README needs one '## ' heading with {marker}, found {len(starts)}")
    start = starts[0]
    end = next((i for i in range(start + 1, len(readme)) if readme[i].startswith("## ")), len(readme))
    return start, end


def paste(readme: list[str], report: list[str], scenario: str) -> list[str]:
    """``readme`` with every table of ``scenario``'s section whose header row is a ``report``
    table's replaced by that table."""
    first, last = section(readme, scenario)
    replacements = {report[start]: report[start:end] for start, end in markdown_tables(report)}
    matched = set()
    out, cursor = [], 0
    for start, end in markdown_tables(readme[first:last]):
        header = readme[first + start]
        if header in replacements and header not in matched:
            out += readme[cursor : first + start] + replacements[header]
            matched.add(header)
            cursor = first + end
    out += readme[cursor:]
    missing = set(replacements) - matched
    if missing:
        raise SystemExit(
            f"error: no table of the {scenario} section has the header {sorted(missing)[0][:60]}...: "
            "add it once by hand"
        )
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("readme", nargs="?", type=Path, default=CAMPAIGN / "README.md")
    parser.add_argument("--scenario", default="s2", help="the results folder beside the README (default s2)")
    args = parser.parse_args()
    tables = args.readme.parent / args.scenario / "tables.md"
    if not tables.is_file():
        sys.exit(f"error: {tables} not found: run `modbench report {tables.parent}` first")
    readme = args.readme.read_text(encoding="utf-8").splitlines()
    pasted = paste(readme, tables.read_text(encoding="utf-8").splitlines(), args.scenario)
    args.readme.write_text("\n".join(pasted) + "\n", encoding="utf-8")
    print(f"{args.readme}: tables from {tables}")


if __name__ == "__main__":
    main()
