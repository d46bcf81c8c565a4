"""The one writer of result pairs and the one number formatter of tables."""

import json
import math

import numpy as np
import pytest
import torch

from strasnet.evaluation.tables import fmt
from strasnet.paths import TMP_MARK
from strasnet.result_files import json_text, write_json, write_pair
from strasnet.tasks.evaluate import write_test_results


def test_write_pair_writes_both_files_in_one_style(tmp_path):
    data = {"b": 1.5, "a": [float("nan"), float("inf"), -float("inf"), 2], "n": np.float32(0.25),
            "t": torch.tensor([1.0, 2.0]), "i": np.int64(3)}
    json_path, md_path = write_pair(tmp_path / "new", "report", data, "# title\n\n| a |")
    assert json_path == tmp_path / "new" / "report.json" and md_path == tmp_path / "new" / "report.md"
    text = json_path.read_text()
    assert text.endswith("}\n") and "\n  \"b\": 1.5" in text  # two-space indent, final newline
    back = json.loads(text)
    assert list(back) == ["b", "a", "n", "t", "i"]  # keys in the order given
    assert back["a"] == [None, None, None, 2]  # non-finite floats are null, not NaN
    assert back["n"] == 0.25 and back["t"] == [1.0, 2.0] and back["i"] == 3
    assert md_path.read_text() == "# title\n\n| a |\n"
    assert not [p for p in (tmp_path / "new").iterdir() if TMP_MARK in p.name]


def test_json_text_is_strict_json():
    text = json_text({"x": float("nan")})
    assert "NaN" not in text and json.loads(text) == {"x": None}


def test_a_failed_write_leaves_the_old_file(tmp_path, monkeypatch):
    write_json(tmp_path / "fit.json", {"v": 1})

    class Unserialisable:
        pass

    with pytest.raises(TypeError):
        write_json(tmp_path / "fit.json", {"v": Unserialisable()})
    assert json.loads((tmp_path / "fit.json").read_text()) == {"v": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["fit.json"]


@pytest.mark.parametrize("name", ["", "a/b", "../x"])
def test_write_pair_refuses_a_name_with_folders(tmp_path, name):
    with pytest.raises(ValueError, match="file name"):
        write_pair(tmp_path, name, {}, "")


@pytest.mark.parametrize("value, spec, missing, expected", [
    (1.23456, ".2f", "-", "1.23"), (0.5, "+.1f", "-", "+0.5"), (12345.678, ".4g", "-", "1.235e+04"),
    (0.904, ".0%", "-", "90%"), (None, ".2f", "-", "-"), (math.nan, ".2f", "n/a", "n/a"),
    (math.inf, ".3f", "", ""), ("text", ".2f", "-", "-"), (np.float32(2.0), ".1f", "-", "2.0"), (3, ".0f", "-", "3"),
])
def test_fmt(value, spec, missing, expected):
    assert fmt(value, spec, missing) == expected


def _strict(text: str):
    """``text`` parsed as JSON that holds no NaN / Infinity (which json.loads would accept)."""
    def refuse(name):
        raise AssertionError(f"{name} in a result file")
    return json.loads(text, parse_constant=refuse)


def test_strasnet_test_writes_its_files_as_strict_json_atomically(tmp_path):
    # what EvaluationTask writes at the end of `strasnet test`: an instrument without masks has
    # a NaN IoU, which results.json holds as null
    results = {"dataset": "d", "split": "test", "image_size": [32, 40], "iou_renderer": "reference", "n_frames": 2,
               "methods": {"raw_ks": {"left": {"t_mae_mm": 1.234, "iou": float("nan")}},
                           "ours": {"left": {"t_mae_mm": 0.5, "iou": 0.75}}}}
    rows = [{"frame": f, "method": m, "abs_err_left_t": 1.0} for f in (0, 1) for m in ("raw_ks", "ours")]
    out = tmp_path / "run"
    write_test_results(out, results, rows)
    text = (out / "results.json").read_text()
    assert text.endswith("\n") and "\n  \"dataset\": \"d\"" in text
    back = _strict(text)
    assert back["methods"]["raw_ks"]["left"] == {"t_mae_mm": 1.234, "iou": None}
    md = (out / "results.md").read_text()
    assert "| raw k_s | 1.23 |  |" in md and "| ours | 0.50 | 0.750 |" in md
    assert (out / "per_frame.csv").read_text().splitlines() == [
        "frame,method,abs_err_left_t", "0,raw_ks,1.0", "0,ours,1.0", "1,raw_ks,1.0", "1,ours,1.0"]
    assert sorted(p.name for p in out.iterdir()) == ["per_frame.csv", "results.json", "results.md"]  # no temporary file
