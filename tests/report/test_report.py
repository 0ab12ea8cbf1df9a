"""nanoflie report: a self-contained page whose figures render in headless Chromium."""

import json
import re
import shutil
from pathlib import Path

import pytest

from nanoflie.commands.cli import main
from nanoflie.sweep.spec import SweepResult, SweepSpec
from nanoflie.sweep.summary import reduce_cells, write_summary

pytestmark = pytest.mark.system

STAGES = ("preprocess", "features", "matching", "ransac", "bundle_adjustment")


def _sweep_folder(out: Path) -> Path:
    """A sweep folder written by the sweep's own writer from two grid points x two seeds."""
    spec = SweepSpec(
        name="lag",
        scenario="hover_mocap",
        axes={"pose_source.mocap.lag_s": (0.05, 0.1)},
        seeds=(0, 1),
    )
    cells = []
    for lag, rmse in ((0.05, (10.0, 12.0)), (0.1, (45.0, 61.0))):
        for seed, xyz in enumerate(rmse):
            hover = {
                "rmse_cm": {"x": xyz / 2, "y": xyz / 2, "z": 1.0, "xyz": xyz},
                "max_cm": {"x": 0, "y": 0, "z": 0, "xyz": 2 * xyz},
            }
            metrics = {"stable": lag < 0.1, "hover": hover, "failure": None}
            cells.append(
                {
                    "key": f"{lag}-{seed}",
                    "point": {"pose_source.mocap.lag_s": lag},
                    "seed": seed,
                    "metrics": metrics,
                }
            )
    out.mkdir(parents=True)
    write_summary(SweepResult(spec, cells, reduce_cells(spec, cells), 0, 0, out))
    return out


@pytest.fixture(scope="module")
def folders(tmp_path_factory):
    d = tmp_path_factory.mktemp("report")
    hover, steps = d / "hover", d / "steps"
    assert main(["fly", "hover_mocap", "--duration", "14", "--out", str(hover), "--quiet"]) == 0
    assert (
        main(
            [
                "fly",
                "waypoints_mocap",
                "--duration",
                "26",
                "--out",
                str(steps),
                "--quiet",
                "--no-figures",
            ]
        )
        == 0
    )
    timed = d / "timed"
    shutil.copytree(hover, timed)
    m = json.loads((timed / "metrics.json").read_text())
    m["estimator"]["diagnostics"] = {
        "timing_ms": {s: [1.0 + i + 0.1 * (k % 7) for k in range(50)] for i, s in enumerate(STAGES)}
    }
    (timed / "metrics.json").write_text(json.dumps(m))
    return [hover, steps, timed, _sweep_folder(d / "sweep")], d


@pytest.fixture(scope="module")
def page(folders):
    dirs, d = folders
    out = d / "report.html"
    assert main(["report", *map(str, dirs), "--out", str(out)]) == 0
    return out, out.read_text()


def test_page_has_the_thesis_tables_and_embedded_figures(page):
    _, text = page
    assert "Table 7.5" in text and "Tables 7.6-7.8" in text and "fig. 7.10" in text
    srcs = re.findall(r'<img[^>]*src="([^"]+)"', text)
    assert len(srcs) >= 8 and all(s.startswith("data:image/png;base64,") for s in srcs)
    assert "http://" not in text and "https://" not in text  # self-contained
    for stage in STAGES:
        assert f">{stage}<" in text  # the timing table names every stage
    assert "waypoints_3d (drawn)" in text and "axes (drawn)" in text  # --no-figures run
    assert "hover_3d.png" in text  # the run's own figure
    assert ">rise time [s]<" in text and ">+z<" in text
    assert "Sweep lag" in text and "class=bad" in text  # the unstable lag 0.1 point is marked


def test_timing_section_is_skipped_without_timing(folders, tmp_path):
    dirs, _ = folders
    out = tmp_path / "r.html"
    assert main(["report", str(dirs[0]), "--out", str(out)]) == 0
    text = out.read_text()
    assert "fig. 7.10" not in text and "Tables 7.6-7.8" not in text and "Table 7.5" in text


def test_bad_folder_exits_2(tmp_path, capsys):
    assert main(["report", str(tmp_path), "--out", str(tmp_path / "r.html")]) == 2
    assert "metrics.json" in capsys.readouterr().err


def _chromium(p):
    try:
        return p.chromium.launch()
    except Exception:
        exe = shutil.which("chromium") or shutil.which("chromium-browser")
        if exe is None:
            pytest.skip("no Chromium: `playwright install chromium` or apt-get install chromium")
        return p.chromium.launch(executable_path=exe, args=["--no-sandbox"])


def test_figures_render_in_headless_chromium(page):
    sync_api = pytest.importorskip("playwright.sync_api", reason="pip install '.[browser]'")
    out, text = page
    n_img = len(re.findall(r"<img ", text))
    with sync_api.sync_playwright() as p:
        browser = _chromium(p)
        try:
            tab = browser.new_page(viewport={"width": 1280, "height": 900})
            tab.goto(out.resolve().as_uri())
            tab.wait_for_load_state("load")
            widths = tab.evaluate(
                "Array.from(document.images).map(i => i.complete ? i.naturalWidth : 0)"
            )
            n_tables = tab.evaluate("document.querySelectorAll('table').length")
        finally:
            browser.close()
    assert len(widths) == n_img and all(w > 100 for w in widths), widths
    assert n_tables >= 4  # hover, steps, timing, sweep


def test_timing_means_from_the_slam_block(folders, tmp_path):
    dirs, _ = folders
    run = tmp_path / "slam_run"
    shutil.copytree(dirs[0], run)
    m = json.loads((run / "metrics.json").read_text())
    means = {"features": 3.5, "matching": 2.25, "bundle_adjustment": 12.0}
    m["estimator"]["diagnostics"] = {"slam": {"stage_ms_mean": means}}
    (run / "metrics.json").write_text(json.dumps(m))
    out = tmp_path / "r.html"
    assert main(["report", str(run), "--out", str(out)]) == 0
    text = out.read_text()
    section = text[text.index("fig. 7.10") : text.index("Trajectories")]
    assert ">3.50<" in section and ">2.25<" in section and ">12.00<" in section
    assert section.count("data:image/png;base64,") == 1


def test_hover_rows_follow_table_7_5_order_whatever_the_folder_order():
    """lag100 sorts before lag75 as text; the table orders rows by lag as the thesis does."""
    from nanoflie.report.folders import RunFolder
    from nanoflie.report.page import hover_table
    from nanoflie.scenario import load_scenario

    hover = {"rmse_cm": dict.fromkeys(("x", "y", "z", "xyz"), 1.0), "window_s": 60.0}
    hover["max_cm"] = hover["rmse_cm"]
    runs = [
        RunFolder(Path(name), {"stable": True, "hover": hover}, load_scenario(name))
        for name in ("hover_mocap_lag100", "hover_mocap_lag75", "hover_mocap")
    ]
    html = hover_table(runs)
    order = [
        html.index(f">{n}<") for n in ("hover_mocap", "hover_mocap_lag75", "hover_mocap_lag100")
    ]
    assert order == sorted(order)
