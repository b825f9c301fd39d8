"""The LAMMPS decks in `lammps_inputs/` and the `-var` variables the runner passes to them.

Every tunable of a deck is a `variable NAME index DEFAULT` line, so the deck runs as it
stands and `lmp -var NAME VALUE` overrides it. LAMMPS silently accepts a `-var` the deck never
uses, so the runner checks every variable it passes against the deck's declarations.
"""

from __future__ import annotations

import re
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[2]
DECK_DIR = REPO_ROOT / "lammps_inputs"
DECKS = {"relax": "relax.lmp", "pristine": "relax.lmp", "frozen": "relax.lmp", "pull": "pull.lmp", "shear": "shear.lmp"}

_INDEX = re.compile(r"^\s*variable\s+(\w+)\s+index\s+(\S+)")
_DEFINED = re.compile(r"\bvariable\s+(\w+)\s+(?:index|equal|atom|string|loop|internal|"
                      r"format|getenv|vector|file|atomfile|python|timer|uloop)\b")
_USED = re.compile(r"\$\{(\w+)\}|\bv_((?:\w|\$\{\w+\})+)")


class DeckError(ValueError):
    pass


def deck_path(kind: str, deck_dir: Path = DECK_DIR) -> Path:
    if kind not in DECKS:
        raise DeckError(f"unknown deck kind {kind!r}; use one of {sorted(DECKS)}")
    return Path(deck_dir) / DECKS[kind]


def _code(text: str) -> list[str]:
    """Deck lines without comments, with `&` continuations joined."""
    lines, buf = [], ""
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].rstrip()  # the decks print no '#'
        if line.endswith("&"):
            buf += line[:-1] + " "
            continue
        lines.append(buf + line)
        buf = ""
    return lines


def index_variables(text: str) -> dict[str, str]:
    """The deck's tunables: `variable NAME index DEFAULT` -> {NAME: DEFAULT}."""
    out = {}
    for line in _code(text):
        m = _INDEX.match(line)
        if m:
            out[m.group(1)] = m.group(2)
    return out


def defined_variables(text: str) -> set[str]:
    """Every variable name the deck defines (any style, also inside `if` commands)."""
    return {m for line in _code(text) for m in _DEFINED.findall(line)}


def used_variables(text: str) -> set[str]:
    """Names referenced as ${name} or v_name; a name built with ${...} (v_snap${slot}_x) is
    returned as written."""
    return {a or b for line in _code(text) for a, b in _USED.findall(line)}


def undefined_variables(text: str) -> set[str]:
    """Referenced names that no `variable` command defines (a ${...} inside a name matches
    any defined name of that shape)."""
    defined = defined_variables(text)
    out = set()
    for name in used_variables(text):
        pattern = re.compile(re.sub(r"\\\$\\\{\w+\\\}", r"\\w+", re.escape(name)) + "$")
        if not any(pattern.match(d) for d in defined):
            out.add(name)
    return out


def check_variables(deck: Path, variables: dict[str, object]) -> None:
    """Raise DeckError for a variable the deck does not declare as `index`."""
    declared = index_variables(Path(deck).read_text())
    unknown = sorted(set(variables) - set(declared))
    if unknown:
        raise DeckError(f"{deck}: no `variable NAME index ...` line for {', '.join(unknown)}; "
                        f"the deck declares {', '.join(sorted(declared))}")


def lmp_command(lmp: Path, deck_name: str, variables: dict[str, object],
                log_name: str = "log.lammps", *, nonbuf: bool = True) -> list[str]:
    """`lmp -in deck -var NAME VALUE ... -log log -screen none -nocite [-nonbuf]` (run in the
    run directory; `-nonbuf` for a log that is followed while it grows)."""
    cmd = [str(lmp), "-in", deck_name]
    for name, value in variables.items():
        text = str(value)
        if not text or any(c.isspace() for c in text):
            raise DeckError(f"-var {name} {text!r}: values must be non-empty without spaces")
        cmd += ["-var", name, text]
    return cmd + ["-log", log_name, "-screen", "none", "-nocite"] + (["-nonbuf"] if nonbuf else [])
