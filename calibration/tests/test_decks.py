"""The decks: header, statement order, variables, the protocol choices of PHYSICS.md s. 3."""

from __future__ import annotations

import re

import pytest

from cntqc_calib.decks import (DeckError, check_variables, deck_path, index_variables,
                               lmp_command, undefined_variables)
from cntqc_calib.lammps import run_once
from cntqc_calib.runner import DUMP_NAME, _relax_variables

KINDS = ("relax", "pull", "shear")


def _text(kind):
    return deck_path(kind).read_text()


def _commands(text):
    """First word of every non-comment command line (top level and inside `if` strings)."""
    out = []
    for line in text.splitlines():
        code = line.split("#", 1)[0].strip()
        if code:
            out.append(code.split()[0].strip('"'))
    return out


@pytest.mark.parametrize("kind", KINDS)
def test_header_says_what_inputs_outputs_units(kind):
    head = _text(kind).split("\n\n", 1)[0]
    assert head.startswith(f"# cntqc {kind}.lmp -- ")
    for key in ("# What:", "# Inputs:", "# Outputs:", "# Units:"):
        assert key in head, f"{kind}.lmp header lacks {key!r}"


@pytest.mark.parametrize("kind", KINDS)
def test_standard_statement_order(kind):
    cmds = _commands(_text(kind))
    first = {c: cmds.index(c) for c in ("variable", "units", "atom_style", "boundary",
                                        "read_data", "pair_style", "pair_coeff", "minimize")}
    assert first["variable"] < first["units"] < first["atom_style"] < first["boundary"] \
        < first["read_data"] < first["pair_style"] < first["pair_coeff"] < first["minimize"]


@pytest.mark.parametrize("kind", KINDS)
def test_every_used_variable_is_defined(kind):
    assert undefined_variables(_text(kind)) == set()


def test_undefined_variable_is_found():
    text = "variable a index 1\nvariable snap0_x atom x\nprint \"${a} ${b} $(v_snap${a}_x) $(v_c)\"\n"
    assert undefined_variables(text) == {"b", "c"}


@pytest.mark.parametrize("kind", KINDS)
def test_tunables_are_index_variables_with_the_protocol_defaults(kind):
    v = index_variables(_text(kind))
    assert float(v["ftol"]) == 1e-4
    assert "potential" in v and "data_file" in v
    assert int(v["cg_max_iter"]) > 0 and int(v["fire_max_iter"]) > 0
    if kind != "relax":
        assert float(v["step_a"]) == 0.05 and float(v["fine_step_a"]) < float(v["step_a"])
        assert v["exclude_walls"] == "1"


@pytest.mark.parametrize("kind", KINDS)
def test_minimiser_settings(kind):
    text = _text(kind)
    # CG with max-norm and quadratic line search, etol 0, FIRE as fallback; min_style resets
    # min_modify, so every min_style is followed by a min_modify
    assert re.search(r"min_modify\s+norm max line quadratic", text)
    assert re.search(r"minimize\s+0\.0 \$\{ftol\}", text)
    assert "min_style fire" in text
    lines = [l.strip().strip('"& ') for l in text.splitlines() if "min_style" in l and
             not l.lstrip().startswith("#")]
    for l in lines:
        after = text[text.index(l):].splitlines()[1]
        assert "min_modify" in after, f"{kind}.lmp: `{l}` not followed by min_modify"


def test_wall_exclusion_only_while_loading():
    # In relax.lmp the only exclusion is the isolated-walls switch of the pristine run,
    # where walls do not interact at all; a free relaxation of interacting walls has none.
    code = [l for l in _text("relax").splitlines()
            if "exclude" in l and not l.lstrip().startswith("#")]
    assert code == ['if "${isolate_walls} == 1" then "neigh_modify exclude molecule/inter all"']
    assert "variable isolate_walls      index 0" in _text("relax")
    for kind in ("pull", "shear"):
        assert 'neigh_modify exclude type 1 2' in _text(kind)


def test_rebo_with_the_potential_as_a_variable():
    for kind in KINDS:
        text = _text(kind)
        assert re.search(r"^pair_style\s+rebo\s*$", text, re.M)
        assert "pair_coeff      * * ${potential} C C C" in text
        assert "lj/cut" not in text  # no vdW in these runs


def test_pull_and_shear_share_the_loading_loop():
    loop = [t[t.index("# ---- loading loop"):] for t in (_text("pull"), _text("shear"))]
    assert loop[0] == loop[1]


def test_runner_variables_are_declared():
    for bridge in ("sp3", "sp2_parallel"):
        for kind in ("relax", "pristine", "frozen"):
            v = _relax_variables(bridge, kind)
            v["potential"] = "x"
            check_variables(deck_path("relax"), v)
    for kind in ("pull", "shear"):
        check_variables(deck_path(kind), {"data_file": "relaxed.data", "dump_file": DUMP_NAME,
                                          "potential": "x"})
    with pytest.raises(DeckError, match="no `variable NAME index ...` line for max_disp"):
        check_variables(deck_path("pull"), {"max_disp": "3"})  # a typo LAMMPS would ignore


def test_lmp_command():
    cmd = lmp_command("/x/lmp", "pull.lmp", {"step_a": 0.02, "potential": "/p/CH.rebo"})
    assert cmd[:3] == ["/x/lmp", "-in", "pull.lmp"]
    assert cmd[3:9] == ["-var", "step_a", "0.02", "-var", "potential", "/p/CH.rebo"]
    assert cmd[cmd.index("-log") + 1] == "log.lammps"
    assert cmd[cmd.index("-screen") + 1] == "none"
    with pytest.raises(DeckError, match="without spaces"):
        lmp_command("lmp", "pull.lmp", {"potential": "/my dir/CH.rebo"})
    assert cmd[-1] == "-nonbuf"
    assert "-nonbuf" not in lmp_command("lmp", "pull.lmp", {}, nonbuf=False)


def test_run_once_checks_the_variables_before_it_starts_lmp(tmp_path):
    # no executable at that path: a started process would raise FileNotFoundError
    with pytest.raises(DeckError, match="no `variable NAME index ...` line for max_disp"):
        run_once(tmp_path / "no-lmp", deck_path("pull"), {"max_disp": "3"}, tmp_path / "w",
                 tmp_path / "w" / "log.lammps")
