"""docs/PERFORMANCE.md is written by the benchmarks, each into its own section.

A section is the text between ``<!-- name -->`` and ``<!-- /name -->``; one
benchmark replaces only its own, so they can run in any order.
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "PERFORMANCE.md"


def replace_section(name: str, body: str, doc: Path = DOC) -> None:
    """Put ``body`` between ``<!-- name -->`` and ``<!-- /name -->`` (appended when missing).

    The file is replaced atomically (temp file + rename), so a benchmark that
    dies mid-write leaves the old file.
    """
    start, end = f"<!-- {name} -->", f"<!-- /{name} -->"
    text = doc.read_text() if doc.exists() else "# Performance\n"
    block = f"{start}\n{body.rstrip()}\n{end}"
    if start in text and end in text:
        before, rest = text.split(start, 1)
        _, after = rest.split(end, 1)
        text = before + block + after
    else:
        text = text.rstrip() + "\n\n" + block + "\n"
    doc.parent.mkdir(exist_ok=True)
    with tempfile.NamedTemporaryFile("w", dir=doc.parent, delete=False) as tmp:
        tmp.write(text)
    os.replace(tmp.name, doc)


def machine() -> str:
    """Cores, CPU model, OS, architecture and Python version, in one line."""
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{os.cpu_count()} cores (nproc), {cpu}, {platform.system()} {platform.machine()}, Python {platform.python_version()}"


def bench_arguments(description: str, quick_help: str) -> argparse.ArgumentParser:
    """The options the side-by-side benchmarks share: ``--quick`` (a smoke run that writes
    nothing unless ``--write``), ``--rounds`` (alternating rounds) and ``--write``."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--quick", action="store_true", help=quick_help)
    ap.add_argument("--rounds", type=int, default=None, help="alternating rounds (default 2)")
    ap.add_argument("--write", action=argparse.BooleanOptionalAction, default=None,
                    help="write docs/PERFORMANCE.md's section (default: yes unless --quick)")  # fmt: skip
    return ap


def command_of(script: str, args: argparse.Namespace) -> str:
    """The command that reproduces a run of ``bench_arguments``, as the section gives it."""
    command = f"python benchmarks/{script}" + (" --quick" if args.quick else "")
    return command + (f" --rounds {args.rounds}" if args.rounds else "")
