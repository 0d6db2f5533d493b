"""``marvo bench synth|matching|vo|pgo``: each bench's room computes its results and formats its
BENCHMARKS.md section (``sim.bench``, ``eval.bench_matching``, ``eval.bench_vo``, ``pgo.bench``); one runner
here prints, writes ``--json`` and writes the section.

BENCHMARKS.md is ``benchmarks_path``, by default in the current folder. A bench's section replaces only
its own ``## ...`` section (``io.atomic.write_markdown_section``); ``--no-write`` leaves the file alone,
and a run whose table is not the benchmark's (``marvo bench matching --validation``, ``--weights``,
``--matchers``, a ``--pairs`` count other than the benchmark's) is never written.
"""
from __future__ import annotations

import json as jsonlib
import os
from dataclasses import dataclass
from typing import Any


@dataclass
class BenchReport:
    """What one bench run hands the runner."""

    results: Any  # the --json content (JSON types only)
    section: str  # the BENCHMARKS.md section, from its "## ..." heading on
    printed: str | None = None  # what the terminal shows; None: the section
    table: bool = True  # False: not the benchmark's table, so never written to BENCHMARKS.md
    not_written: str = ""  # said instead of writing when ``table`` is False


def report_bench(report: BenchReport, json: str | os.PathLike | None = None, no_write: bool = False,
                 benchmarks_path: str | os.PathLike = "BENCHMARKS.md") -> int:
    """Print the report, write ``json`` (atomically) and the BENCHMARKS.md section; returns the exit code."""
    from marvo.io.atomic import atomic_write_text, write_markdown_section

    print(report.section if report.printed is None else report.printed)
    if json:
        atomic_write_text(json, jsonlib.dumps(report.results, indent=2) + "\n")
    if not no_write and report.table:
        write_markdown_section(benchmarks_path, report.section)
    elif not no_write and report.not_written:
        print(report.not_written)
    return 0


def synth_command(quick=False, json=None, no_write=False, benchmarks_path="BENCHMARKS.md",
                  sizes=((640, 480), (320, 240))) -> int:
    """CLI handler of ``marvo bench synth [--quick] [--json F] [--no-write]``."""
    from marvo.sim.bench import render_section, run_bench, summary_lines

    results = run_bench(quick, sizes)
    command = ".venv/bin/marvo bench synth" + (" --quick" if quick else "")
    return report_bench(BenchReport(results, render_section(results, command), printed="\n".join(summary_lines(results))),
                        json, no_write, benchmarks_path)


def matching_command(quick=False, json=None, no_write=False, benchmarks_path="BENCHMARKS.md", pairs=None,
                     matchers=None, weights=None, validation=False) -> int:
    """CLI handler of ``marvo bench matching [--quick] [--pairs N] [--matchers A,B] [--weights LABEL=PATH]
    [--validation]``."""
    from marvo.errors import MarvoError
    from marvo.eval.bench_matching import MATCHERS, PAIRS_PER_SPLIT, markdown_section, parse_weights, run_benchmark

    names = MATCHERS if matchers is None else tuple(n.strip() for n in matchers.split(",") if n.strip())
    extra = parse_weights(weights)
    command = "marvo bench matching" + (" --quick" if quick else "") + (f" --pairs {pairs}" if pairs else "") \
        + (f" --matchers {','.join(names)}" if matchers is not None else "") \
        + "".join(f" --weights {w}" for w in weights or ()) + (" --validation" if validation else "")
    results = run_benchmark(quick, matchers=names, pairs=pairs, validation=validation, weights=extra,
                            timing=not validation)
    if not results["matchers"]:
        raise MarvoError("no matcher could be loaded; see `marvo match --help` and install the shipped weights")
    table = not (validation or extra or matchers is not None or (pairs and not quick and int(pairs) != PAIRS_PER_SPLIT))
    return report_bench(BenchReport(results, markdown_section(results, command), table=table,
                                    not_written="marvo: not written to BENCHMARKS.md (validation, --weights, "
                                                "--matchers or --pairs run)"),
                        json, no_write, benchmarks_path)


def vo_command(quick=False, json=None, no_write=False, benchmarks_path="BENCHMARKS.md", resume=False) -> int:
    """CLI handler of ``marvo bench vo [--quick] [--json F [--resume]] [--no-write]``: with ``--json`` the
    results so far are written after each dive, and ``--resume`` keeps the dives F already holds."""
    import logging

    from marvo.eval.bench_vo import markdown_section, run_bench

    logging.basicConfig(level=logging.WARNING, format="marvo: %(levelname)s: %(message)s")
    results = run_bench(quick, progress_json=json, resume=resume)
    command = "marvo bench vo" + (" --quick" if quick else "")
    return report_bench(BenchReport(results, markdown_section(results, command, quick)), json, no_write, benchmarks_path)


def pgo_command(quick=False, json=None, no_write=False, benchmarks_path="BENCHMARKS.md", data=None) -> int:
    """CLI handler of ``marvo bench pgo [--quick] [--json F] [--no-write]``; ``data``: the folder of the real
    graphs (default ``$MARVO_DATA/posegraph``)."""
    import torch

    from marvo.pgo.bench import agent_scores, render_section, run_bench
    from marvo.pgo.policy import load_policy

    torch.set_num_threads(1)
    rows = run_bench(quick, data)
    section = render_section(rows, quick, agent_scores(load_policy()[0]))
    return report_bench(BenchReport(rows, section), json, no_write, benchmarks_path)
