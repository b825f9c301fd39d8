"""The records files follow calibration/RECORDS.md, are written atomically, and are left
alone when nothing changed."""

from __future__ import annotations

import json
import re
from pathlib import Path

from cntqc_calib.analysis import IncrementRow
from cntqc_calib.records import CSV_COLUMNS, write_records

RECORDS_MD = Path(__file__).resolve().parents[1] / "RECORDS.md"


def contract_csv_columns() -> list[str]:
    text = RECORDS_MD.read_text()
    table = text[text.index("| column |"):text.index("## `calibration/records/<bridge>_<mode>.json`")]
    return re.findall(r"^\| `(\w+)` \|", table, re.M)


def contract_json_fields() -> set[str]:
    text = RECORDS_MD.read_text()
    section = text[text.index("## `calibration/records/<bridge>_<mode>.json`"):]
    section = section.split("\n## ", 1)[0].split("\n", 1)[1]
    while re.search(r"\([^()]*\)", section):  # drop the explanations in parentheses
        section = re.sub(r"\([^()]*\)", "", section)
    return set(re.findall(r"`(\w+)`", section))


def _rows():
    return [IncrementRow(k, 0.05 * k, -1.0 + 0.01 * k, 0.5 * k, 1.6, 1.5, 10, True, k > 1)
            for k in range(3)]


def test_csv_columns_are_the_contract():
    assert list(CSV_COLUMNS) == contract_csv_columns()


def test_write_then_unchanged_then_changed(tmp_path):
    meta = {"bridge": "sp3", "mode": "pull", "git_revision": "r1", "date": "d1"}
    assert write_records(tmp_path, "sp3", "pull", _rows(), meta)
    csv = (tmp_path / "sp3_pull.csv").read_text().splitlines()
    assert csv[0] == ",".join(contract_csv_columns())
    assert csv[2] == "1,0.050000,-0.99000000,0.50000000,1.60000,1.50000,10,true,false"
    assert csv[3].endswith(",true,true")
    # only the volatile provenance differs: nothing is rewritten
    assert not write_records(tmp_path, "sp3", "pull", _rows(),
                             dict(meta, git_revision="r2", date="d2"))
    assert json.loads((tmp_path / "sp3_pull.json").read_text())["git_revision"] == "r1"
    rows = _rows()
    rows[2].force_ev_per_a = 9.0
    assert write_records(tmp_path, "sp3", "pull", rows, dict(meta, git_revision="r2"))
    assert json.loads((tmp_path / "sp3_pull.json").read_text())["git_revision"] == "r2"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sp3_pull.csv", "sp3_pull.json"]
