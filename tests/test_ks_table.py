"""The k_s table of recorded joints (data/ks_table.py): lookups by frame index and by file name,
a dataset's frames.csv as it is, and a one-line error naming file, row and column for each kind
of bad table."""

from __future__ import annotations

import numpy as np
import pytest

from strasnet.data.format import read_dataset
from strasnet.data.ks_table import KsTableError, read_ks_table
from strasnet.robot.config import default_robot

ROBOT = default_robot()
HEADER = "frame," + ",".join(f"ks_{n}" for n in ROBOT.joints.names)


def write(tmp_path, text: str, name: str = "ks.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


def test_lookup_by_frame_index(tmp_path):
    path = write(tmp_path, f"{HEADER},note\n2,1,2,3,4,5,6,x\n\n0,10,-20,0.5,11,12,-1,y\n")
    table = read_ks_table(path, ROBOT)
    assert len(table) == 2 and table.images is None
    assert table.lookup(0).tolist() == [10, -20, 0.5, 11, 12, -1]
    assert table.lookup(2).tolist() == [1, 2, 3, 4, 5, 6]
    assert table.lookup(1) is None
    assert table.lookup(2, name="whatever.png").tolist() == [1, 2, 3, 4, 5, 6]  # no image column


def test_lookup_by_image_name_columns_in_any_order(tmp_path):
    cols = [f"ks_{n}" for n in ROBOT.joints.names][::-1]
    path = write(tmp_path, "image," + ",".join(cols) + "\nclip/a.png,6,5,4,3,2,1\nb.png,1,1,1,1,1,1\n")
    table = read_ks_table(path, ROBOT)
    assert table.lookup(name="clip/a.png").tolist() == [1, 2, 3, 4, 5, 6]  # robot order
    assert table.lookup(name="a.png").tolist() == [1, 2, 3, 4, 5, 6]  # the file name alone
    assert table.lookup(0, name="c.png") is None and table.lookup(0) is None


def test_a_datasets_frames_csv_serves_as_it_is(tiny_dataset):
    ds = read_dataset(tiny_dataset)
    table = read_ks_table(tiny_dataset / "frames.csv", ds.robot)
    truth = read_ks_table(tiny_dataset / "frames.csv", ds.robot, prefix="k_")
    for i, rec in enumerate(ds.records):
        name = rec.image.split("/")[-1]
        assert np.allclose(table.lookup(i, name), rec.ks, atol=1e-4)
        assert np.allclose(truth.lookup(name=rec.image), rec.k, atol=1e-4)


@pytest.mark.parametrize("text, pieces", [
    ("", ["is empty"]),
    (HEADER + "\n", ["no rows"]),
    (HEADER.replace(",ks_right_b", "") + "\n0,1,2,3,4,5\n", ["missing column(s) ks_right_b"]),
    (HEADER.replace("frame,", "id,") + "\n0,1,2,3,4,5,6\n", ["'frame' column", "'image' column"]),
    (HEADER + "\n0,1,2,3,4,5,6\n1,1,2,abc,4,5,6\n", ["row 2", "column ks_left_b", "'abc' is not a number"]),
    (HEADER + "\n0,1,2,3,4,,6\n", ["row 1", "column ks_right_r", "empty"]),
    (HEADER + "\n0,1,2,3,4,5,nan\n", ["row 1", "column ks_right_b", "not a finite"]),
    (HEADER + "\n0,1,2,3,4,5,6\n0,1,2,3,4,5,6\n", ["row 2", "column frame", "already in row 1"]),
    (HEADER + "\n1.5,1,2,3,4,5,6\n", ["row 1", "column frame", "not an integer"]),
    (HEADER + "\n-1,1,2,3,4,5,6\n", ["row 1", "column frame", "negative"]),
    (HEADER + "\n0,1,2,3,4,5\n", ["row 1", "6 field(s)", "header has 7"]),
    (HEADER + "\n0,1,2000,3,4,5,6\n", ["row 1", "column ks_left_r", "far outside", "deg"]),
    (HEADER + ",frame\n0,1,2,3,4,5,6,0\n", ["repeats column(s) frame"]),
])
def test_bad_tables_give_one_line_naming_file_row_and_column(tmp_path, text, pieces):
    path = write(tmp_path, text)
    with pytest.raises(KsTableError) as err:
        read_ks_table(path, ROBOT)
    message = str(err.value)
    assert "\n" not in message and message.startswith(str(path))
    for piece in pieces:
        assert piece in message, message


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(KsTableError, match="no such file"):
        read_ks_table(tmp_path / "nope.csv", ROBOT)
    with pytest.raises(KsTableError, match="is a folder"):
        read_ks_table(tmp_path, ROBOT)
