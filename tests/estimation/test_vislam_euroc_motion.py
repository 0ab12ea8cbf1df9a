"""``nanoflie slam`` on real EuRoC MH_01 frames that start in motion, on a raw IMU.

The shared window (7 s, hand-held motion, set down at 19.9-20.35 s), the same window cut at
19.9 s (no standstill anywhere) and the window with 1 s of frames removed from its middle
(a loss, then recovery: a new segment, after relocalisation, a new map, or tracking
straight on after the gap). The data sits beside the repository or where ``NANOFLIE_DATA``
says; the variants are made in tmp_path (euroc_cut.py). Skipped without the data.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from euroc_cut import cut_copy, data_root, first_frame_s

from nanoflie.commands.cli import main

pytestmark = pytest.mark.system

MH01 = data_root() / "euroc_mh01_dev"
# EuRoC MH_01's gyro bias (the window's README: gyro minus the ground-truth rate)
MH01_GYRO_BIAS_Z = 0.079
needs_mh01 = pytest.mark.skipif(not (MH01 / "mav0").is_dir(),
                                reason="the EuRoC MH_01 window is not here")


def _slam(dataset: Path, out: Path, capsys) -> tuple[int, dict, str]:
    code = main(["slam", str(dataset), "--out", str(out)])
    err = capsys.readouterr().err
    return code, json.loads((out / "metrics.json").read_text()), err


def _accepted(m: dict) -> None:
    """The acceptance figures of issue 25: poses over 85 % of the span, ATE SE(3) at most
    3 cm, Sim(3) scale error at most 5 %."""
    assert m["coverage"]["span_frac"] >= 0.85, m["coverage"]
    assert m["ate_se3"]["rmse_cm"] <= 3.0, m["ate_se3"]
    assert abs(m["scale_error_pct"]) <= 5.0, m["scale_error_pct"]
    imu = m["slam"]["scale"]["imu"]
    assert m["slam"]["scale"]["method"] == "imu" and imu["ok"]
    assert abs(imu["gyro_bias_rad_s"][2] - MH01_GYRO_BIAS_Z) < 0.01


@needs_mh01
def test_mh01_window_starts_in_motion(tmp_path: Path, capsys) -> None:
    code, m, err = _slam(MH01, tmp_path / "out", capsys)
    assert code == 0
    _accepted(m)
    assert m["estimator"]["status"] == "ok" and m["estimator"]["notes"] == []
    # the standstill comes 6 s after the first frame: it gave neither the bias nor the attitude
    assert m["imu_start"]["t0"] > first_frame_s(MH01) + 5.0


@needs_mh01
def test_mh01_cut_before_the_set_down_has_no_standstill(tmp_path: Path, capsys) -> None:
    cut = cut_copy(MH01, tmp_path / "cut", t_end_s=5.9)  # 19.9 s of MH_01
    code, m, _ = _slam(cut, tmp_path / "out", capsys)
    assert code == 0
    assert m["imu_start"] == {"standstill": False}
    _accepted(m)


@needs_mh01
def test_mh01_gap_is_a_loss_and_a_recovery(tmp_path: Path, capsys) -> None:
    gap = cut_copy(MH01, tmp_path / "gap", gap_s=(3.0, 4.0))
    code, m, err = _slam(gap, tmp_path / "out", capsys)
    assert code == 0
    segs = m["segments"]
    assert len(segs) >= 2 and segs[0]["ended"] in ("lost", "new map", "frame gap")
    for seg in (segs[0], segs[-1]):
        assert "ate_se3" in seg and seg["ate_se3"]["rmse_cm"] <= 3.0, seg
    # the second segment starts within 1 s of the gap's end (4 s) and runs to the end
    first = segs[1]["t_first_pose"]
    assert first is not None and first - first_frame_s(MH01) < 5.0
    assert segs[-1]["ended"] == "end of run" and segs[-1]["poses"] >= 40
    said = ("lost at t", "no frames after t")
    assert any(n.startswith(said) for n in m["estimator"]["notes"])
    assert any(x in err for x in said)


@needs_mh01
def test_mh01_covered_lens_starts_a_new_map(tmp_path: Path, capsys) -> None:
    """1.5 s of black frames: the map is lost for more than ``new_map_after_lost`` frames, a
    new one is started; the lost map's IMU scale gets a last try and its poses are kept."""
    blank = cut_copy(MH01, tmp_path / "blank", blank_s=(2.0, 3.5))
    code, m, err = _slam(blank, tmp_path / "out", capsys)
    assert code == 0
    assert m["estimator"]["new_maps"] == 1 and "re-initialised 1 time" in err
    first = m["segments"][0]
    assert first["ended"] == "new map" and first["poses"] >= 30
    assert first["ate_se3"]["rmse_cm"] <= 3.0 and abs(first["scale_error_pct"]) <= 5.0
    assert m["segments"][1]["how"] == "new map"
    assert any("started a new map" in n for n in m["estimator"]["notes"])
