"""What `strasnet predict` writes: predictions.csv (a row per frame) and predictions.json.

predictions.csv, one row per frame in input order, physical units in the header::

    frame, name, time_s, clip,
    <joint>_<unit>            the raw prediction (e.g. left_t_mm, left_r_deg, left_b_mm), every joint
    <joint>_filtered_<unit>   the temporally filtered value (= raw with --filter none)
    <joint>_std_<unit>        the per-frame standard deviation (empty without ensemble / augmentation)
    fit_score                 L_r(x_hat, x) / L_r(x_b, x) under the predicted joints (empty without decoder)
    ks_<joint>_<unit>         the measured joints, when the input has them (dataset, --ks)

On a dataset with ground truth the JSON's ``errors`` give, per joint, the mean absolute error of
the raw and the filtered prediction against k, and against k_s, beside raw k_s against k.

A file, folder or dataset's rows are kept until the end and written whole (:meth:`PredictionLog.write`);
a live run's go straight to the file (:meth:`PredictionLog.stream_to`): the header with the first
row, then each row flushed as it is added, with the live run's ``extra`` columns after fit_score.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Any

import numpy as np

from strasnet.evaluation.tables import fmt
from strasnet.inference.filter_metrics import filter_metrics
from strasnet.inference.sources import Frame
from strasnet.paths import write_atomically
from strasnet.result_files import write_json
from strasnet.robot.config import Robot


CELL = ".7g"  # a number of predictions.csv: float32 holds about 7 digits; empty where none


def _cells(values) -> list[str]:
    return [fmt(v, CELL, missing="") for v in values]


class PredictionLog:
    """Rows of predictions.csv, kept in memory until the end (a few hundred bytes a frame), or
    streamed to the file as they come (:meth:`stream_to`)."""

    def __init__(self, robot: Robot, has_std: bool, extra: tuple[str, ...] = ()):
        self.extra = list(extra)
        self.stream_path: Path | None = None
        self._file = self._writer = None
        self._streamed = 0
        self.names = list(robot.joints.names)
        self.units = list(robot.joints.units)
        self.has_std = has_std
        self.rows: list[dict[str, Any]] = []
        self.any_ks = False
        self.times: list[float] = []
        self.clips: list[str | None] = []
        self.pairs: dict[str, list[np.ndarray]] = {"raw": [], "filtered": [], "ks": [], "k": []}

    @property
    def count(self) -> int:
        return self._streamed if self.stream_path is not None else len(self.rows)

    def columns(self, suffix: str) -> list[str]:
        mid = f"_{suffix}" if suffix else ""
        return [f"{n}{mid}_{u}" for n, u in zip(self.names, self.units)]

    def header(self) -> list[str]:
        head = ["frame", "name", "time_s", "clip", *self.columns(""), *self.columns("filtered"), *self.columns("std"),
                "fit_score"]
        head += self.extra
        if self.any_ks:
            head += [f"ks_{c}" for c in self.columns("")]
        return head

    def add(self, frame: Frame, raw: np.ndarray, filtered: np.ndarray, std: np.ndarray | None,
            fit: float | None, ks: np.ndarray | None, extra: dict[str, str] | None = None) -> None:
        row: dict[str, Any] = {"frame": frame.index, "name": frame.name, "time_s": f"{frame.time_s:.6f}",
                               "clip": frame.clip or "", "fit_score": fmt(fit, CELL, missing=""), **(extra or {})}
        row.update(zip(self.columns(""), _cells(raw)))
        row.update(zip(self.columns("filtered"), _cells(filtered)))
        row.update(zip(self.columns("std"), _cells(std) if std is not None else [""] * len(raw)))
        if ks is not None:
            self.any_ks = True
            row.update(zip([f"ks_{c}" for c in self.columns("")], _cells(ks)))
        if self.stream_path is not None:
            self._stream_row(row)
            return
        self.rows.append(row)
        self.times.append(frame.time_s)
        self.clips.append(frame.clip)
        nan = np.full(len(raw), np.nan)
        for key, v in (("raw", raw), ("filtered", filtered), ("k", frame.k), ("ks", ks)):
            self.pairs[key].append(np.asarray(v if v is not None else nan, dtype=float))

    def errors(self) -> dict[str, Any] | None:
        """MAE per joint (physical units) against k and k_s on the frames that have them; None when
        no frame has either."""
        v = {key: np.stack(vals) for key, vals in self.pairs.items()} if self.rows else {}
        out: dict[str, Any] = {}
        for ref in ("k", "ks"):
            if not v or np.isnan(v[ref]).all(axis=1).all():
                continue
            have = ~np.isnan(v[ref]).any(axis=1)
            out[f"frames_with_{ref}"] = int(have.sum())
            for key in ("raw", "filtered") + (("ks",) if ref == "k" else ()):
                if np.isnan(v[key][have]).any():
                    continue
                mae = np.abs(v[key][have] - v[ref][have]).mean(axis=0)
                out[f"{key}_vs_{ref}"] = {n: round(float(e), 4) for n, e in zip(self.names, mae)}
        return {"units": dict(zip(self.names, self.units)), **out} if out else None

    def filter_metrics(self) -> dict[str, Any] | None:
        """Raw and filtered MAE against k, and the lag (s) the filter adds (the shift of the
        filtered values that best matches the raw ones: psi's own errors would blur a lag read
        against k), per joint and clip of 3 or more frames with k
        (:func:`strasnet.inference.filter_metrics.filter_metrics`), and their mean weighted by
        frames; None without ground truth."""
        if not self.rows or np.isnan(np.stack(self.pairs["k"])).any():
            return None
        v = {key: np.stack(vals) for key, vals in self.pairs.items()}
        clips = np.array([str(c) for c in self.clips])
        per_clip, weights = {}, []
        for c in dict.fromkeys(clips):
            sel = clips == c
            if sel.sum() >= 3:
                t = np.array(self.times)[sel]
                per_clip[c] = filter_metrics(t, v["k"][sel], v["raw"][sel], v["filtered"][sel], names=self.names)
                added = filter_metrics(t, v["raw"][sel], v["raw"][sel], v["filtered"][sel], names=self.names)
                for n in self.names:
                    per_clip[c][n]["lag_s"] = added[n]["lag_s"]
                weights.append(sel.sum())
        if not per_clip:
            return None
        w = np.array(weights, float) / sum(weights)
        mean = {n: {m: round(float(sum(wi * pc[n][m] for wi, pc in zip(w, per_clip.values()))), 4)
                    for m in ("mae_raw", "mae_filtered", "lag_s")} for n in self.names}
        return {"mean_over_clips": mean, "clips": len(per_clip), "units": dict(zip(self.names, self.units))}

    def stream_to(self, path: Path) -> None:
        """Write every row added from now on straight to ``path`` (no k_s columns): the file and
        its folder appear with the first row, the header first, and each row is flushed to the
        operating system as it is added, so a killed run keeps every finished row; an earlier run's
        predictions.json beside it goes with the first row. Rows are not
        kept in memory (no ``errors`` or ``filter_metrics``)."""
        self.stream_path = Path(path)

    def _stream_row(self, row: dict[str, Any]) -> None:
        if self._file is None:
            self.stream_path.parent.mkdir(parents=True, exist_ok=True)
            self.stream_path.with_suffix(".json").unlink(missing_ok=True)  # an earlier run's summary
            self._file = open(self.stream_path, "w", newline="", encoding="utf-8")
            self._writer = csv.DictWriter(self._file, fieldnames=self.header(), restval="")
            self._writer.writeheader()
        self._writer.writerow(row)
        self._file.flush()
        self._streamed += 1

    def close(self) -> None:
        """Close a streamed file."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def write_csv(self, path: Path) -> Path:
        header = self.header()

        def write(tmp: Path) -> None:
            with open(tmp, "w", newline="", encoding="utf-8") as f:
                w = csv.DictWriter(f, fieldnames=header, restval="")
                w.writeheader()
                w.writerows(self.rows)

        return write_atomically(path, write)

    def write(self, out: Path, summary: dict[str, Any]) -> None:
        """predictions.csv, then predictions.json (the JSON last: its presence means both are whole)."""
        self.write_csv(out / "predictions.csv")
        write_json(out / "predictions.json", summary)
