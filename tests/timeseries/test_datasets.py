import importlib.util

import pytest
import torch

from timeseries.datasets import japanese_vowels, read_ts

FILE = """# a hand-written file of the UEA/UCR format
@problemName Tiny
@timeStamps false
@missing false
@univariate false
@dimensions 2
@equalLength false
@classLabel true up down
@data
1.0,2.0,3.0:4.0,5.0,6.0:down
0.5,-0.5:1.5,2.5:up
"""


def test_the_reader_pads_cases_of_different_lengths(tmp_path):
    path = tmp_path / "tiny.ts"
    path.write_text(FILE)
    data = read_ts(path)
    assert data.name == "Tiny" and data.classes == ("up", "down")
    expected = torch.tensor(
        [[[1.0, 4.0], [2.0, 5.0], [3.0, 6.0]], [[0.5, 1.5], [-0.5, 2.5], [0.0, 0.0]]],
        dtype=torch.float64,
    )
    assert torch.equal(data.values, expected)
    assert data.lengths.tolist() == [3, 2] and data.labels.tolist() == [1, 0]


@pytest.mark.parametrize(
    "case, message",
    [
        ("1,?,3:1,2,3:up", "missing values"),
        ("1,2:1,2,3:up", "different lengths"),
        ("1,2:1,2:left", r"labels \['left'\] are not among"),
    ],
)
def test_the_reader_refuses_what_it_cannot_read(tmp_path, case, message):
    path = tmp_path / "bad.ts"
    path.write_text(FILE.split("@data")[0] + "@data\n" + case + "\n")
    with pytest.raises(ValueError, match=message):
        read_ts(path)


@pytest.mark.skipif(importlib.util.find_spec("sktime") is None, reason="sktime not installed")
def test_japanese_vowels_has_its_published_shape():
    train, test = japanese_vowels("train"), japanese_vowels("test")
    assert train.values.shape[::2] == (270, 12) and test.values.shape[::2] == (370, 12)
    assert len(train.classes) == 9 and int(train.lengths.min()) == 7
    assert int(max(train.lengths.max(), test.lengths.max())) == 29
