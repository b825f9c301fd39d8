"""Parsing the LAMMPS logs of the cntqc decks.

The decks print one line per event with a fixed prefix and `key=value` fields:
`CNTQC_SETUP`, `CNTQC_STAGE`, `CNTQC_RECORD` (one per accepted load increment), `CNTQC_UNDO`
(a coarse increment undone for refinement) and `CNTQC_DONE` (the very last line). Only
lines that start with the prefix count: LAMMPS echoes the `print` commands themselves into the
log, indented and with the unexpanded `${...}`, and those lines never start with it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

PREFIX = "CNTQC_"
DONE_TAG = "CNTQC_DONE"


class LammpsRunError(RuntimeError):
    """A LAMMPS run that did not produce complete, usable output."""


class LammpsErrorInLog(LammpsRunError):
    pass


class TruncatedLog(LammpsRunError):
    pass


class MalformedRecord(LammpsRunError):
    pass


def _value(text: str) -> int | float | str:
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


@dataclass
class Line:
    tag: str  # e.g. "CNTQC_RECORD"
    fields: dict
    line_no: int  # 1-based line number in the log


@dataclass
class LogResult:
    path: Path
    lines: list[Line] = field(default_factory=list)

    def tagged(self, tag: str) -> list[Line]:
        return [l for l in self.lines if l.tag == tag]

    @property
    def records(self) -> list[Line]:
        return self.tagged("CNTQC_RECORD")

    @property
    def done(self) -> Line:
        return self.tagged(DONE_TAG)[-1]


def parse_line(text: str, line_no: int = 0) -> Line | None:
    """A `CNTQC_<TAG> key=value ...` line, or None for any other line."""
    if not text.startswith(PREFIX):
        return None
    tag, *rest = text.split()
    fields = {}
    for item in rest:
        key, sep, val = item.partition("=")
        if not sep or not key:
            raise MalformedRecord(f"line {line_no}: field {item!r} of {tag} is not key=value")
        fields[key] = _value(val)
    return Line(tag, fields, line_no)


RUNNER_RERUN = "python -m cntqc_calib run --force"


def parse_log(path: Path, display: str | None = None, rerun: str = RUNNER_RERUN) -> LogResult:
    """Parse a finished cntqc LAMMPS log.

    Raises LammpsErrorInLog if LAMMPS reported an `ERROR`, TruncatedLog if the final
    `CNTQC_DONE` line is missing (the run was killed or is still going). `display` is the name
    used for the file in messages (default: the path as given); `rerun` is the command the
    messages suggest for running the job again.
    """
    path = Path(path)
    name = display or str(path)
    if not path.is_file():
        raise TruncatedLog(f"{name} does not exist: LAMMPS did not start or wrote no log. "
                           f"Fix: run the job again (`{rerun}`).")
    text = path.read_text(errors="replace").splitlines()
    result = LogResult(path)
    for k, raw in enumerate(text, start=1):
        if raw.startswith("ERROR"):
            msg = raw.strip()
            last = next((t.strip() for t in text[k:k + 3]
                         if t.startswith(("Last command:", "Last input line:"))), "")
            raise LammpsErrorInLog(
                f"LAMMPS stopped with an error: {msg}" + (f" ({last})" if last else "")
                + f"; see {name} line {k}. Fix the input named there (deck variable, data "
                "file or potential path) and run again.")
        line = parse_line(raw, k)
        if line is not None:
            result.lines.append(line)
    if not result.tagged(DONE_TAG):
        last_line = len(text)
        raise TruncatedLog(
            f"{name} ends at line {last_line} without the final `{DONE_TAG}` line: the LAMMPS "
            f"run was interrupted (killed, out of time or memory). Fix: run again with "
            f"`{rerun}`.")
    return result
