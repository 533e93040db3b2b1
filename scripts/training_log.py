"""
SB3's stdout tables (what a verbose rl-zoo run prints every few episodes) as one CSV row per table, keyed by the full
logger names (``train/selector_activation/0_gaussian``, ``rollout/selected_2_categorical``, ...), so that the
selector, spread and trust-region statistics of a finished run can be kept beside its evaluations and plotted.

Usage: python scripts/training_log.py logs/results-dmc/stdout/000_hmp_nkcd_...log [resume_....log ...] -o training_log.csv
    [--keys K ...] [--summary train/selector_activation rollout/selected --every 20000]

A run continued with ``python -m sb3_hmp.resume`` printed into more than one file: pass them in order. Each resume
starts at its checkpoint's step, so the earlier files' tables after that step (work that was done again) are dropped.
"""

import argparse
import csv
import re
import sys
from pathlib import Path

ROW = re.compile(r"^\|\s*(\S[^|]*?)\s*\|\s*([^|]*?)\s*\|$")
# What sb3_hmp.zoo.resume prints before it trains on.
RESUMED_AT = re.compile(r"^Resuming .+? at (\d+) steps from ", flags=re.MULTILINE)


def parse_tables(text: str) -> list[dict[str, float]]:
    """
    :param text: The output of a run.
    :return: One dict per printed table, ``group/key -> value``, numbers only (strings such as ``n/a`` are dropped).
    """
    tables: list[dict[str, float]] = []
    current: dict[str, float] | None = None
    group = ""
    for line in text.splitlines():
        if line.startswith("----"):
            if current:
                tables.append(current)
            current = {}
            continue
        match = ROW.match(line)
        if match is None or current is None:
            continue
        key, value = match.groups()
        if value == "" and key.endswith("/"):  # a group header, e.g. "| train/ |  |"
            group = key
            continue
        try:
            current[f"{group}{key}"] = float(value)
        except ValueError:
            pass
    if current:
        tables.append(current)
    return [table for table in tables if "time/total_timesteps" in table]


def join_resumed(texts: list[str]) -> list[dict[str, float]]:
    """
    :param texts: The output of a run, then of each of its resumes, in order.
    :return: The tables of the run as it stands: each resume's tables replace those of the earlier outputs from its
        checkpoint's step on.
    :raises ValueError: If an output after the first is not a resume's.
    """
    tables = parse_tables(texts[0])
    for number, text in enumerate(texts[1:], start=2):
        resumed = RESUMED_AT.search(text)
        if resumed is None:
            raise ValueError(f"output {number} is not a resume's (no 'Resuming ... at N steps' line); pass the run's first.")
        checkpoint = int(resumed.group(1))
        tables = [table for table in tables if table["time/total_timesteps"] <= checkpoint] + parse_tables(text)
    return tables


def summary(tables: list[dict[str, float]], prefixes: list[str], every: int) -> str:
    """
    :return: A markdown table of the columns that start with one of ``prefixes``, at the first table at or after
        every multiple of ``every`` env steps, each column at its latest value by then (SB3 prints rollout and
        evaluation statistics in different tables); column names without the prefix's group.
    """
    columns = sorted({key for table in tables for key in table if any(key.startswith(p) for p in prefixes)})
    picked, next_step, latest = [], every, {}
    for table in tables:
        latest.update(table)
        if table["time/total_timesteps"] >= next_step:
            picked.append(dict(latest))
            next_step = (int(table["time/total_timesteps"]) // every + 1) * every
    short = [column.split("/", 1)[1] for column in columns]
    lines = ["| env steps | " + " | ".join(short) + " |", "|---:|" + "---:|" * len(columns)]
    for table in picked:
        cells = [f"{table[c]:.3g}" if c in table else "" for c in columns]
        lines.append(f"| {int(table['time/total_timesteps'])} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("logs", type=Path, nargs="+", help="a run's stdout, then those of its resumes")
    parser.add_argument("-o", "--output", type=Path, required=True, help="CSV to write")
    parser.add_argument("--keys", nargs="*", default=None, help="columns to keep (default: all)")
    parser.add_argument("--summary", nargs="*", default=None, help="print a markdown table of the keys with these prefixes")
    parser.add_argument("--every", type=int, default=10_000, help="env steps between the summary's rows")
    args = parser.parse_args(argv)
    for log in args.logs:
        if not log.is_file():
            parser.error(f"{log}: no such file. Pass the stdout of a run, e.g. logs/results-dmc/stdout/000_....log.")
    try:
        tables = join_resumed([log.read_text() for log in args.logs])
    except ValueError as error:
        parser.error(str(error))
    if not tables:
        parser.error(f"{' '.join(map(str, args.logs))} holds no SB3 logger tables (was the run verbose?).")
    wanted = {key for table in tables for key in table} if args.keys is None else set(args.keys)
    columns = ["time/total_timesteps", *sorted(wanted - {"time/total_timesteps"})]
    args.output.parent.mkdir(parents=True, exist_ok=True)
    with args.output.open("w", newline="") as file:
        writer = csv.DictWriter(file, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(tables)
    print(f"{len(tables)} tables, {len(columns)} columns -> {args.output}")
    if args.summary:
        print(summary(tables, args.summary, args.every))
    return 0


if __name__ == "__main__":
    sys.exit(main())
