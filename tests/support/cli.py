"""What the CLI tests check of a failed command: the contract's one error line."""

from __future__ import annotations

from click.testing import Result

__all__ = ["one_error_line"]


def one_error_line(result: Result) -> str:
    """The single ``error: ...`` stderr line of a command that exited 1 without a
    traceback (the CLI contract for bad input)."""
    assert result.exit_code == 1, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), result.stderr
    assert "Traceback" not in result.output
    return str(lines[0])
