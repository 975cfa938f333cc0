"""Classification data sets of sequences: a reader of the UEA/UCR ``.ts`` format and the
Japanese Vowels split as sktime ships it in its package data (the ``datasets`` extra;
nothing is downloaded, and sktime is not imported, only its data files read)."""

from __future__ import annotations

import importlib.util
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch


@dataclass(frozen=True)
class SequenceData:
    """Sequences of different lengths in one padded batch.

    Attributes:
        values: (B, T, M) float64, each sequence padded with zeros after its end.
        lengths: (B,) int64.
        labels: (B,) int64 indices into ``classes``.
        classes: the class labels as the file names them, in the order of the header.
        name: the problem's name.
    """

    values: torch.Tensor
    lengths: torch.Tensor
    labels: torch.Tensor
    classes: tuple[str, ...]
    name: str


def read_ts(path: str | os.PathLike) -> SequenceData:
    """Read a ``.ts`` file of the UEA/UCR archive (sktime's format): a header of ``@``
    lines, then one case per line, its dimensions separated by ``:`` and their values by
    ``,``, the class label last. Equal and unequal lengths, one or many dimensions;
    time stamps and missing values (``?``) are refused with a message."""
    path = Path(path)
    header: dict[str, str] = {}
    cases: list[np.ndarray] = []
    labels: list[str] = []
    in_data = False
    for number, raw in enumerate(path.read_text().splitlines(), 1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if not in_data:
            if line.lower() == "@data":
                in_data = True
                continue
            key, _, value = line[1:].partition(" ")
            header[key.lower()] = value.strip()
            continue
        *dimensions, label = line.split(":")
        if not dimensions:
            raise ValueError(f"{path.name}:{number}: a case needs values and a class label")
        if "?" in line:
            raise ValueError(f"{path.name}:{number}: missing values ('?') are not supported")
        if "(" in line:
            raise ValueError(f"{path.name}:{number}: time stamps are not supported")
        series = [np.array(d.split(","), dtype=np.float64) for d in dimensions]
        if len({len(s) for s in series}) != 1:
            raise ValueError(f"{path.name}:{number}: the dimensions have different lengths")
        cases.append(np.stack(series, -1))  # (T_b, M)
        labels.append(label.strip())
    if not in_data or not cases:
        raise ValueError(f"{path.name} has no @data section with cases")
    if len({c.shape[1] for c in cases}) != 1:
        raise ValueError(f"{path.name}: cases have different numbers of dimensions")
    declared = header.get("classlabel", "").split()
    classes = tuple(declared[1:]) if declared[:1] == ["true"] else tuple(sorted(set(labels)))
    unknown = sorted(set(labels) - set(classes))
    if unknown:
        raise ValueError(f"{path.name}: labels {unknown[:5]} are not among {list(classes)}")
    lengths = np.array([len(c) for c in cases])
    values = np.zeros((len(cases), lengths.max(), cases[0].shape[1]))
    starts = np.cumsum(lengths) - lengths
    rows = np.repeat(np.arange(len(cases)), lengths)
    values[rows, np.arange(lengths.sum()) - np.repeat(starts, lengths)] = np.concatenate(cases)
    index = {c: k for k, c in enumerate(classes)}
    return SequenceData(
        torch.from_numpy(values),
        torch.from_numpy(lengths).long(),
        torch.tensor([index[label] for label in labels], dtype=torch.int64),
        classes,
        header.get("problemname", path.stem),
    )


def japanese_vowels(split: str = "train") -> SequenceData:
    """Kudo, Toyama & Shimbo's Japanese Vowels (9 speakers, 12 LPC cepstrum channels, 7–29
    steps): ``"train"`` (270 utterances) or ``"test"`` (370), read from the files sktime
    ships (``pip install sktime``; sktime itself is not imported)."""
    if split not in ("train", "test"):
        raise ValueError(f"split must be 'train' or 'test', got {split!r}")
    spec = importlib.util.find_spec("sktime")
    if spec is None or not spec.submodule_search_locations:
        raise ImportError("japanese_vowels reads sktime's package data: pip install sktime")
    folder = Path(spec.submodule_search_locations[0]) / "datasets" / "data" / "JapaneseVowels"
    return read_ts(folder / f"JapaneseVowels_{split.upper()}.ts")
