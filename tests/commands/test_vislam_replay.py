"""Offline equals online: ``nanoflie slam`` on a ``nanoflie record`` of vislam_eval replays the
scenario's start procedure (``mav0/scenario.yaml``) and scores like the online SLAM."""

from __future__ import annotations

import argparse
import json

import pytest
import yaml

import nanoflie.commands.slam as offline
from nanoflie.commands.record import EurocRecorder
from nanoflie.flight.sim import fly
from nanoflie.scenario import load_scenario

pytestmark = pytest.mark.system

DURATION_S = 11.0  # the lift, the first map after it (start_s + min_wait_s) and a hover


@pytest.fixture(scope="module")
def replay(tmp_path_factory):
    """One flight: the online score, and the recording it wrote (the recorder never changes it)."""
    root = tmp_path_factory.mktemp("vislam_replay")
    rec = EurocRecorder(root / "ds", 0, video=False)
    result = fly(load_scenario("vislam_eval"), seed=0, duration_s=DURATION_S, observers=[rec])
    parser = argparse.ArgumentParser()
    offline.add_arguments(parser)
    assert offline.run(parser.parse_args([str(root / "ds"), "--out", str(root / "slam")])) == 0
    metrics = json.loads((root / "slam/metrics.json").read_text())
    return root, result.source_diagnostics["score"], metrics


def test_record_writes_the_scenario_it_flew(replay) -> None:
    root, _, metrics = replay
    doc = yaml.safe_load((root / "ds/mav0/scenario.yaml").read_text())
    vo = doc["pose_source"]["vislam"]
    assert doc["name"] == "vislam_eval" and vo["start_s"] == 1.4
    assert vo["slam"]["init"]["min_wait_s"] == 5.0
    assert metrics["start_procedure"] == {"scenario": "vislam_eval", "start_s": 1.4,
                                          "init_min_wait_s": 5.0}


def test_offline_scale_and_ate_match_the_online_slam(replay) -> None:
    _, online, metrics = replay
    assert metrics["estimator"]["status"] == "ok" and metrics["scale_method"] == "baro"
    on_se3, off_se3 = online["ate_se3"]["rmse_cm"], metrics["ate_se3"]["rmse_cm"]
    assert off_se3 <= 1.3 * on_se3 + 0.5, (off_se3, on_se3)
    # the scale: the barometric baseline of the lift, not the 1 m fallback (2.8x off)
    assert abs(metrics["scale_error_pct"]) <= max(10.0, 2.0 * abs(online["scale_error_pct"]))


def test_scenario_none_gives_the_defaults(replay, tmp_path) -> None:
    root, _, _ = replay
    parser = argparse.ArgumentParser()
    offline.add_arguments(parser)
    args = parser.parse_args([str(root / "ds"), "--out", str(tmp_path / "o"), "--scenario",
                              "none", "--max-frames", "5"])
    offline.run(args)
    metrics = json.loads((tmp_path / "o/metrics.json").read_text())
    assert metrics["start_procedure"] == {"scenario": None, "start_s": 0.0,
                                          "init_min_wait_s": 0.0}
