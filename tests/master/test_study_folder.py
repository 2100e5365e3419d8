"""A study's --out folder: this study's results are continued with --resume, another study's are refused,
--force replaces either; each refusal is one line and exit 2, before anything is built or run."""
from __future__ import annotations

import csv
import io
import json

import pytest

from master.cli.main import main
from master.studies.spec import StudyError, load_study
from master.studies.study import claim_folder, columns_of

STUDY = """controllers = ["pid1"]
scenarios = ["sine"]
stop_time = 0.5

[grid]
"plant.m2" = [1.0, 1.5]
"""


def _line(values: list[str]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerow(values)
    return buf.getvalue()


@pytest.fixture
def study(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(STUDY)
    return load_study(path)


def _held(out, study, run_ids, header=None):
    """A runs.csv of the given run ids (the other columns left empty) and the study.json that names its file."""
    out.mkdir(exist_ok=True)
    columns = header or columns_of(study)
    text = _line(columns) + "".join(_line([r] + [""] * (len(columns) - 1)) for r in run_ids)
    (out / "runs.csv").write_text(text)
    (out / "study.json").write_text(json.dumps({"study_file": "theirs.toml"}))
    return text


def test_this_studys_runs_need_resume_and_are_kept(tmp_path, study):
    out = tmp_path / "out"
    text = _held(out, study, [study.runs()[0].run_id])
    with pytest.raises(StudyError, match=r"already holds runs: pass --resume to continue the study \(1 of its 2 "):
        claim_folder(out, study, columns_of(study), resume=False, force=False)
    assert claim_folder(out, study, columns_of(study), resume=True, force=False) is False
    assert (out / "runs.csv").read_text() == text


@pytest.mark.parametrize("case", ["another run", "other columns"])
def test_another_studys_results_are_refused_even_with_resume(tmp_path, study, case):
    out = tmp_path / "out"
    if case == "another run":
        text = _held(out, study, [study.runs()[0].run_id, "0123456789abcdef"])
        what = "1 run\\(s\\) that mine.toml does not plan"
    else:
        text = _held(out, study, [], header=["run_id", "controller", "status"])
        what = "other columns"
    for resume in (False, True):
        with pytest.raises(StudyError, match=rf"holds the results of another study \(theirs.toml: {what}\): choose "
                                             "another --out folder, or pass --force"):
            claim_folder(out, study, columns_of(study), resume=resume, force=False)
    assert (out / "runs.csv").read_text() == text


def test_force_removes_the_studys_files_and_starts_afresh(tmp_path, study):
    out = tmp_path / "out"
    _held(out, study, ["0123456789abcdef"])
    (out / "SUMMARY.md").write_text("old")
    (out / "steady_rms_box.png").write_bytes(b"old")
    (out / "series" / "0123456789abcdef").mkdir(parents=True)
    (out / "notes.txt").write_text("the user's own file")
    assert claim_folder(out, study, columns_of(study), resume=False, force=True) is True
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]


def test_an_empty_or_header_only_folder_is_no_claim(tmp_path, study):
    out = tmp_path / "out"
    out.mkdir()
    assert claim_folder(out, study, columns_of(study), resume=False, force=False) is False
    _held(out, study, [])
    assert claim_folder(out, study, columns_of(study), resume=False, force=False) is False


def test_the_command_refuses_in_one_line_before_building_anything(tmp_path, study, capsys):
    out = tmp_path / "out"
    _held(out, study, ["0123456789abcdef"])
    fmus = tmp_path / "fmus"
    assert main(["study", str(tmp_path / "mine.toml"), "--out", str(out), "--fmu-dir", str(fmus), "--resume"]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: --out {out} holds the results of another study (theirs.toml")
    assert err.count("\n") == 1
    assert not fmus.exists()
    assert main(["study", str(tmp_path / "mine.toml"), "--out", str(out), "--resume", "--force"]) == 2
    assert capsys.readouterr().err == "error: --resume and --force are not allowed together: --resume continues " \
                                      "the study in --out, --force replaces its results\n"
