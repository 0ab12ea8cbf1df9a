"""Property-based fuzzing of the input boundaries (issue "Hardening"): the scenario loader, the
camera YAML reader, the dataset reader and the report's summary reader. Whatever the input, each
either loads it or raises :class:`~nanoflie.core.errors.NanoflieError` (a ScenarioError naming the
file), never another exception, and its message stays short."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from nanoflie.analysis.dataset import load_euroc
from nanoflie.core.config import to_dict
from nanoflie.core.errors import NanoflieError
from nanoflie.core.geometry.camera_yaml import load_camera_calibration
from nanoflie.report.folders import read_summary as _read_summary
from nanoflie.report.page import sweep_section
from nanoflie.scenario import load_scenario

pytestmark = pytest.mark.system

EXAMPLES = int(os.environ.get("NANOFLIE_FUZZ_EXAMPLES", "40"))  # more for a longer hunt
# The suite's run draws the same examples every time (a regression suite must not be flaky);
# a hunt with NANOFLIE_FUZZ_EXAMPLES draws new ones.
DERANDOMIZE = "NANOFLIE_FUZZ_EXAMPLES" not in os.environ
FUZZ = settings(
    max_examples=EXAMPLES,
    deadline=None,
    database=None,
    derandomize=DERANDOMIZE,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
MAX_MESSAGE = 2000  # characters: every message quotes input through a bounded repr

# -- values and documents ------------------------------------------------------------------------

HUGE_INTS = st.integers(min_value=-(10**40), max_value=10**40) | st.sampled_from(
    [2**63, -(2**63) - 1, 10**400, 0, -1, 1]
)
SCALARS = (
    st.none()
    | st.booleans()
    | HUGE_INTS
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.sampled_from([1e308, -1e308, 5e-324, 1e-300, "$x^$", "$\\frac{$", "<b>&amp;"])
    | st.text(max_size=20)
)
KEYS = st.sampled_from(
    [
        "name",
        "seed",
        "duration_s",
        "mission",
        "world",
        "pose_source",
        "controller",
        "vehicle",
        "description",
        "segments",
        "goal",
        "kind",
        "mocap",
        "takeoff",
        "model",
        "width",
        "height",
        "intrinsics",
        "omega",
        "distortion",
        "camera_model",
        "distortion_model",
        "resolution",
        "T_BS",
        "rows",
        "cols",
        "data",
        "rate_hz",
        "distortion_coefficients",
    ]
) | st.text(max_size=8)
# YAML keys may be any scalar (an int, null, a bool): readers must not sort or hash-assume them
ANY_KEYS = KEYS | st.integers(-3, 3) | st.none() | st.booleans()
VALUES = st.recursive(
    SCALARS,
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(ANY_KEYS, inner, max_size=5),
    max_leaves=25,
)
DOCUMENTS = st.dictionaries(ANY_KEYS, VALUES, max_size=6)


def _dump(doc) -> str:
    return yaml.safe_dump(doc, allow_unicode=True, sort_keys=False)


def _nested(depth: int, kind: str) -> str:
    if kind == "flow-list":
        return "description: " + "[" * depth + "]" * depth + "\n"
    if kind == "flow-map":
        return "description: " + "{a: " * depth + "1" + "}" * depth + "\n"
    return "".join("  " * i + f"k{i}:\n" for i in range(depth)) + "  " * depth + "leaf\n"


ALIASED = st.sampled_from(
    [
        "a: &x [1, 2]\nb: *x\n",
        "name: &n hover\ndescription: *n\n",
        "base: &b {duration_s: 1}\nmission:\n  <<: *b\n",
        "mission: {segments: [&s {goal: [0, 0, 1]}, *s]}\n",
        "description: &d\n  - *d\n",  # a recursive alias
        "seed: &s 3\n*s : 4\n",
    ]
)
TEXT_DOCS = (
    st.text(max_size=200)
    | DOCUMENTS.map(_dump)
    | ALIASED
    | st.builds(_nested, st.integers(1, 3000), st.sampled_from(["flow-list", "flow-map", "block"]))
)


def _check_error(exc: NanoflieError) -> None:
    assert len(str(exc)) < MAX_MESSAGE, str(exc)[:300]


# -- the scenario loader -------------------------------------------------------------------------


@FUZZ
@given(text=TEXT_DOCS)
def test_scenario_loader_on_arbitrary_yaml(text: str, tmp_path: Path) -> None:
    path = tmp_path / "fuzz.yaml"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        load_scenario(str(path))
    except NanoflieError as exc:
        _check_error(exc)


def _leaf_paths(tree, prefix: str = "") -> list[str]:
    if isinstance(tree, dict):
        return [p for k, v in tree.items() for p in _leaf_paths(v, f"{prefix}{k}.")]
    return [prefix[:-1]]


LEAVES = _leaf_paths(to_dict(load_scenario("hover_mocap")))


@FUZZ
@given(key=st.sampled_from(LEAVES), value=VALUES)
def test_scenario_overrides_with_arbitrary_values(key: str, value) -> None:
    """Any value (huge, NaN, nested, of another type) under any real key: loaded or refused."""
    text = json.dumps(value, allow_nan=True, default=str)
    try:
        load_scenario("hover_mocap", [f"{key}={text}"])
    except NanoflieError as exc:
        _check_error(exc)


@FUZZ
@given(text=st.text(max_size=60))
def test_scenario_override_text(text: str) -> None:
    try:
        load_scenario("hover_mocap", [text])
    except NanoflieError as exc:
        _check_error(exc)


@pytest.mark.parametrize(
    "text", [_nested(d, k) for d in (200, 5000) for k in ("flow-list", "flow-map", "block")]
)
def test_deep_nesting_is_refused(text: str, tmp_path: Path) -> None:
    path = tmp_path / "deep.yaml"
    path.write_text(text)
    with pytest.raises(NanoflieError):
        load_scenario(str(path))


# -- the camera YAML reader ----------------------------------------------------------------------

CAMERA_DOCS = st.fixed_dictionaries(
    {},
    optional={
        "model": st.sampled_from(["fov", "pinhole-radtan", "equidistant"]) | VALUES,
        "camera_model": st.just("pinhole") | VALUES,
        "distortion_model": st.sampled_from(["radial-tangential", "equidistant"]) | VALUES,
        "width": HUGE_INTS | VALUES,
        "height": HUGE_INTS | VALUES,
        "intrinsics": st.lists(SCALARS, min_size=4, max_size=4) | VALUES,
        "omega": SCALARS,
        "distortion": st.lists(SCALARS, min_size=4, max_size=4) | VALUES,
        "distortion_coefficients": st.lists(SCALARS, min_size=4, max_size=4) | VALUES,
        "resolution": st.lists(SCALARS, min_size=2, max_size=2) | VALUES,
        "T_BS": st.fixed_dictionaries(
            {
                "rows": st.just(4) | SCALARS,
                "cols": st.just(4) | SCALARS,
                "data": st.lists(SCALARS, min_size=16, max_size=16) | VALUES,
            }
        )
        | VALUES,
        "rate_hz": SCALARS,
    },
).flatmap(lambda d: st.dictionaries(ANY_KEYS, VALUES, max_size=2).map(lambda extra: {**extra, **d}))


@FUZZ
@given(data=st.binary(max_size=300) | DOCUMENTS.map(lambda d: _dump(d).encode()))
def test_camera_reader_on_arbitrary_bytes(data: bytes, tmp_path: Path) -> None:
    path = tmp_path / "cam.yaml"
    path.write_bytes(data)
    try:
        load_camera_calibration(path)
    except NanoflieError as exc:
        _check_error(exc)


@FUZZ
@given(doc=CAMERA_DOCS, header=st.booleans())
def test_camera_reader_on_near_valid_documents(doc: dict, header: bool, tmp_path: Path) -> None:
    path = tmp_path / "sensor.yaml"
    path.write_text(("%YAML:1.0\n" if header else "") + _dump(doc))
    try:
        cal = load_camera_calibration(path)
    except NanoflieError as exc:
        _check_error(exc)
        return
    cam = cal.camera
    assert cam.width > 0 and cam.height > 0 and math.isfinite(cam.fx) and cam.fx > 0
    assert cal.T_BS is None or cal.T_BS.shape == (4, 4)


# -- the dataset reader --------------------------------------------------------------------------

CELL = (
    st.integers(0, 10**12).map(str)
    | HUGE_INTS.map(str)
    | st.floats(allow_nan=True, allow_infinity=True).map(repr)
    | st.sampled_from(["", " ", "nan", "-inf", "1e999", "0x10", "1_0", "#", "\x00", "é"])
    | st.text(max_size=6)
)
ROW = st.lists(CELL, min_size=0, max_size=18).map(",".join)
CSV = st.lists(ROW, max_size=8).map("\n".join) | st.binary(max_size=120).map(
    lambda b: b.decode("latin-1")
)
FILE_NAMES = st.sampled_from(
    ["1.png", "", ".", "..", "../../x.png", "/etc/passwd", "a" * 300, "sub/2.png", "\x00.png"]
) | st.text(max_size=10)


def _stamped(rows: list[list[str]]) -> str:
    return "\n".join(",".join(r) for r in rows)


def _good_rows(n_cols: int, n: int) -> str:
    return _stamped([[str(1000 * (k + 1))] + ["0.5"] * (n_cols - 1) for k in range(n)])


@st.composite
def dataset_files(draw) -> dict[str, bytes]:
    """A mav0/ tree: each file either good, garbage csv rows, or arbitrary bytes."""
    layout = {
        "imu0/data.csv": 7,
        "state_groundtruth_estimate0/data.csv": 17,
        "attitude0/data.csv": 8,
        "baro0/data.csv": 4,
        "baro_ref0/data.csv": 4,
    }
    files: dict[str, bytes] = {}
    for rel, n_cols in layout.items():
        kind = draw(st.sampled_from(["absent", "good", "garbage", "bytes"]))
        if kind == "good":
            files[rel] = _good_rows(n_cols, draw(st.integers(0, 4))).encode()
        elif kind == "garbage":
            files[rel] = (_good_rows(n_cols, 2) + "\n" + draw(CSV)).encode("utf-8", "replace")
        elif kind == "bytes":
            files[rel] = draw(st.binary(max_size=80))
    for cam in ("cam0", "depth0"):
        names = draw(st.lists(FILE_NAMES, max_size=4))
        if draw(st.booleans()):
            rows = [[str(1000 * (k + 1)), n] for k, n in enumerate(names)]
            files[f"{cam}/data.csv"] = (_stamped(rows) + "\n" + draw(CSV)).encode(
                "utf-8", "replace"
            )
        for n in names[:2]:
            if n and "/" not in n and "\x00" not in n and n not in (".", "..") and len(n) < 200:
                files[f"{cam}/data/{n}"] = draw(st.binary(max_size=40))  # a garbage image
    if draw(st.booleans()):
        files["cam0/sensor.yaml"] = draw(
            st.binary(max_size=60) | CAMERA_DOCS.map(lambda d: _dump(d).encode())
        )
    if draw(st.booleans()):
        files["cam0/T_BS.yaml"] = draw(DOCUMENTS.map(lambda d: _dump(d).encode()))
    if draw(st.booleans()):
        files["recording.yaml"] = draw(
            st.sampled_from([b"complete: false\n", b"complete: true\n", b"\xff\xfe", b"[1, 2"])
        )
    return files


@FUZZ
@given(files=dataset_files())
def test_dataset_reader_on_garbage_folders(files: dict[str, bytes], tmp_path: Path) -> None:
    root = tmp_path / f"ds{len(list(tmp_path.iterdir()))}" / "mav0"
    root.mkdir(parents=True)
    for rel, data in files.items():
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(data)
    try:
        ds = load_euroc(root.parent)
    except NanoflieError as exc:
        _check_error(exc)
        return
    for stream in (ds.cam0, ds.depth):
        if stream is not None:  # every listed frame is a file inside its folder
            assert len(stream.paths) == len(stream.t_ns)
            for p in stream.paths:
                assert p.is_file() and root in p.resolve().parents
    if ds.imu is not None:
        assert np.isfinite(ds.imu.acc_B_m_s2).all() and ds.imu.t_ns.dtype == np.int64


# -- the report's summary reader -----------------------------------------------------------------

NUMBERS = st.none() | st.floats(allow_nan=True, allow_infinity=True) | HUGE_INTS | st.booleans()
ROW_DOC = st.fixed_dictionaries(
    {
        "n": NUMBERS,
        "stable_fraction": NUMBERS,
        "rmse_cm": st.fixed_dictionaries(
            {a: st.fixed_dictionaries({"mean": NUMBERS, "std": NUMBERS}) for a in "xyz"}
            | {"xyz": st.fixed_dictionaries({"mean": NUMBERS, "std": NUMBERS})}
        ),
        "max_xyz_cm": st.fixed_dictionaries({"mean": NUMBERS}),
        "point": st.dictionaries(st.sampled_from(["a.lag_s", "b.gain"]), VALUES, max_size=2),
    }
)
SUMMARY = st.fixed_dictionaries(
    {},
    optional={
        "axes": st.lists(st.sampled_from(["a.lag_s", "b.gain"]), max_size=2) | VALUES,
        "rows": st.lists(ROW_DOC | VALUES, max_size=3) | VALUES,
        "sweep": st.dictionaries(
            st.sampled_from(["name", "scenario", "seeds", "unstable_rmse_cm"]), VALUES
        )
        | VALUES,
    },
)


def _json_text(value) -> str:
    return json.dumps(value, allow_nan=True, default=str)


@FUZZ
@given(
    text=SUMMARY.map(_json_text)
    | VALUES.map(_json_text)
    | st.text(max_size=80)
    | st.integers(1, 50_000).map(lambda d: "[" * d + "]" * d)
)
def test_summary_reader_on_arbitrary_json(text: str, tmp_path: Path) -> None:
    path = tmp_path / "summary.json"
    path.write_text(text, encoding="utf-8", errors="surrogatepass")
    try:
        summary = _read_summary(path)
    except NanoflieError as exc:
        _check_error(exc)
        return
    html = sweep_section(_folder(tmp_path, summary))  # what the report draws from it
    assert html.startswith("<h2>")


@st.composite
def sweep_summaries(draw) -> dict:
    """Shaped like a sweep's summary (every row has every axis), values anything."""
    axes = draw(
        st.lists(st.sampled_from(["a.lag_s", "b.gain"]), min_size=1, max_size=2, unique=True)
    )
    point = st.fixed_dictionaries({a: SCALARS for a in axes})
    real = st.none() | st.floats(allow_nan=True, allow_infinity=True) | st.integers(-99, 10**6)
    row = st.fixed_dictionaries(
        {
            "n": real,
            "stable_fraction": real,
            "rmse_cm": st.fixed_dictionaries(
                {a: st.fixed_dictionaries({"mean": real, "std": real}) for a in (*"xyz", "xyz")}
            ),
            "max_xyz_cm": st.fixed_dictionaries({"mean": real}),
            "point": point,
        }
    )
    rows = draw(st.lists(row, min_size=1, max_size=4))
    sweep = draw(
        st.fixed_dictionaries(
            {}, optional={"unstable_rmse_cm": SCALARS, "name": VALUES, "seeds": VALUES}
        )
    )
    return {"axes": axes, "rows": rows, "sweep": sweep}


@settings(
    max_examples=max(15, EXAMPLES // 3),
    deadline=None,
    database=None,
    derandomize=DERANDOMIZE,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@given(summary=sweep_summaries())
def test_summary_reader_then_figure(summary: dict, tmp_path: Path) -> None:
    """Summaries shaped like a sweep's, drawn (the matplotlib figure is the slow part)."""
    path = tmp_path / "summary.json"
    path.write_text(_json_text(summary))
    try:
        checked = _read_summary(path)
    except NanoflieError as exc:
        _check_error(exc)
        return
    assert sweep_section(_folder(tmp_path, checked)).startswith("<h2>")


def _folder(path: Path, summary: dict):
    from nanoflie.report.folders import SweepFolder

    return SweepFolder(path, summary)
