"""The training-step benchmark (bench/speed_train.py): every variant timed, the report written."""

from __future__ import annotations

import json

import pytest

from strasnet.bench import speed_train


@pytest.mark.filterwarnings("ignore")
def test_every_variant_is_timed_and_reported(tmp_path):
    speed_train.bench(["16x24"], rounds=1, threads=1, parts=False, gemm_n=128, out=tmp_path)
    result = json.loads((tmp_path / "bench-train-step.json").read_text())
    assert [s["variant"] for s in result["steps"]] == speed_train.VARIANTS
    assert all(s["median_ms"] > 0 and s["runs"] == 1 for s in result["steps"])
    # x_b as uint8 (3 bytes a pixel) and the hole as bool (1 byte a pixel), per cached frame
    assert result["xb_cache_bytes_per_frame"] == {"16x24": 4 * 16 * 24}
    md = (tmp_path / "bench-train-step.md").read_text()
    assert "## Step at 16 x 24" in md and "bf16-mixed-cl + x_b cache" in md


def test_a_size_that_is_not_hxw_is_refused():
    from strasnet.errors import UsageError

    assert speed_train.parse_sizes(["64x80", "16X24"]) == [(64, 80), (16, 24)]
    for bad in ("64", "64x", "0x80", "64x80x3"):
        with pytest.raises(UsageError, match="is not HxW"):
            speed_train.parse_sizes([bad])
