"""`bearing-screen --help` stays light: the parser imports no engine, ORM or progress bar."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from app.auth.roles import USER_ROLES
from app.cli import simulate
from engine.dynamics import KERNELS

ROOT = Path(__file__).resolve().parents[2]


def test_the_parser_imports_nothing_heavy() -> None:
    code = (
        "import sys\n"
        "from app.cli import build_parser\n"
        "build_parser().format_help()\n"
        "heavy = {'numpy', 'scipy', 'sqlalchemy', 'pydantic', 'tqdm', 'fastapi', 'engine'}\n"
        "print(sorted(heavy & {m.split('.')[0] for m in sys.modules}))\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_the_parser_choices_are_the_ones_of_the_code_they_name() -> None:
    # Written out in app.cli so that --help imports neither the engine nor the ORM.
    assert simulate.KERNELS == KERNELS


def test_the_role_choices_are_the_user_roles() -> None:
    # token create and user create offer exactly the roles app.auth.roles decides about.
    from app.cli import build_parser

    commands = build_parser()._subparsers._group_actions[0].choices
    for group in ("token", "user"):
        create = commands[group]._subparsers._group_actions[0].choices["create"]
        role = next(a for a in create._actions if a.dest == "role")
        assert tuple(role.choices) == USER_ROLES
