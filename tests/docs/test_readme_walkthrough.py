"""README.md's REST walkthrough, run as written: its shell blocks, extracted from the
README, run top to bottom by bash against the live server they start (on a free port,
as ``$PORT``), with ``.venv/bin`` standing for this test's Python. What they print is
checked, and that they leave nothing behind and write only what .gitignore covers."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SECTION = "## Service (REST API for test rigs)"


def walkthrough_blocks(readme: str) -> list[str]:
    """The ```sh blocks of the README's service section, in order."""
    section = readme.split(SECTION, 1)[1].split("\n## ", 1)[0]
    return re.findall(r"^```sh\n(.*?)^```$", section, flags=re.S | re.M)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _venv(work: Path) -> None:
    """``.venv/bin/python`` and ``.venv/bin/bearing-screen`` of this test's interpreter."""
    bin_dir = work / ".venv" / "bin"
    bin_dir.mkdir(parents=True)
    (bin_dir / "python").symlink_to(sys.executable)
    cli = bin_dir / "bearing-screen"
    cli.write_text(f'#!/bin/sh\nexec "{sys.executable}" -m app.cli "$@"\n')
    cli.chmod(0o755)


def _end_processes_in(work: Path) -> None:
    """End what the walkthrough's server left running in its folder (its pool workers)."""
    for proc_dir in Path("/proc").glob("[0-9]*"):
        try:
            if Path(os.readlink(proc_dir / "cwd")) == work:
                os.kill(int(proc_dir.name), signal.SIGTERM)
        except (OSError, ValueError):
            continue


def test_the_walkthrough_has_its_own_port_and_data() -> None:
    script = "\n".join(walkthrough_blocks((ROOT / "README.md").read_text()))
    assert "PORT=${PORT:-" in script and "${PORT:-8000}" not in script
    assert ":8000" not in script and "--port 8000" not in script
    assert not re.search(r"/jobs/\d", script), "a job id is written out"
    assert "--data-dir demo-data" not in script  # make demo's directory
    ignored = subprocess.run(
        ["git", "check-ignore", "walkthrough-data/x", "walkthrough-demo/x", "B0001-3815.f32",
         "cwru-6205.json", "service-data/x"],
        cwd=ROOT, capture_output=True, text=True,
    )  # fmt: skip
    assert ignored.returncode == 0 and len(ignored.stdout.split()) == 5, ignored


def test_the_readme_walkthrough_runs_as_written(tmp_path: Path) -> None:
    blocks = walkthrough_blocks((ROOT / "README.md").read_text())
    assert len(blocks) >= 3
    work = tmp_path / "checkout"
    work.mkdir()
    _venv(work)
    env = {
        **{k: v for k, v in os.environ.items() if not k.startswith("BEARING_SCREEN_")},
        "PORT": str(_free_port()),
        "PYTHONPATH": str(ROOT),
        "BEARING_SCREEN_WORKERS": "1",
        "BEARING_SCREEN_INGEST_WORKERS": "1",
    }
    logs = tmp_path / "logs"
    logs.mkdir()
    # Files, not pipes: the server's job and ingest pool processes may outlive it for a
    # moment (they notice their parent's death on their own), and would hold a pipe open.
    with (logs / "out").open("w") as stdout, (logs / "err").open("w") as stderr:
        proc = subprocess.run(
            ["bash", "-c", "\n".join(blocks)],
            cwd=work,
            env=env,
            stdout=stdout,
            stderr=stderr,
            timeout=420,
        )
    _end_processes_in(work)
    out, err = (logs / "out").read_text(), (logs / "err").read_text()
    assert proc.returncode in (0, 143), err[-3000:]  # `wait` on the killed server
    assert '{"status":"ok"}' in out, out
    assert re.search(r'"rms_m_s2".* -> 201', out), out
    assert "same key again -> 201" in out and "same bytes, no key -> 200" in out, out
    jobs = re.findall(r'"kind":"(\w+)".*?"status":"(\w+)"', out)
    assert [k for k, _ in jobs] == ["ingest_zip", "criterion", "screen"], jobs
    assert all(s == "done" for _, s in jobs), out
    assert out.count('"bearings"') >= 1 and "serial,role,grease_fraction" in out, out
    assert re.search(r'^\{"n": \d+, "counts": .*"pass_rate"', out, re.M), out  # to_screen
    assert re.search(r'"decided": \d+, "agree": \d+', out), out  # references
    assert '"serial":"B0001"' in out, out
    assert "Traceback" not in err, err[-3000:]
    assert sorted(p.name for p in work.iterdir()) == [".venv"], "left behind"
