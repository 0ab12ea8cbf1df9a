"""Reading EuRoC-layout datasets: those ``nanoflie record`` writes and real EuRoC sequences.

:func:`load_euroc` takes the sequence folder (holding ``mav0/``) or ``mav0/`` itself and reads
``cam0``, ``imu0`` and ``state_groundtruth_estimate0``, plus nanoflie's extra sensors where
present: ``baro0``, ``baro_ref0``, ``attitude0`` and ``depth0``. A real EuRoC sequence has no
barometer or attitude; those fields are None. Timestamps stay integer nanoseconds (``t_ns``);
``t`` properties give seconds. Malformed files raise
:class:`~nanoflie.core.errors.ScenarioError` naming the file and the line.

As published: the ``sensor.yaml`` files may start with OpenCV's ``%YAML:1.0`` line; the ground
truth may use the original EuRoC header (``#timestamp, p_RS_R_x [m], ...``) or the OpenVINS
one (``#time(ns),px,py,pz,qw,...``), whose columns are in the same order. Frames that
``data.csv`` lists but whose image is absent (a cut excerpt, dropped frames) are skipped with
one warning giving their count; :attr:`ImageStream.missing` keeps that count.

TUM-VI (EuRoC export, 512x512 fisheye cameras): ``cam0/`` has no ``sensor.yaml``; the
calibration is Kalibr's ``camchain.yaml`` (equidistant model, ``T_cam_imu``) in ``mav0/``, the
sequence folder or its ``dso/`` folder (:func:`find_camchain`), and the ground truth is
``mocap0/data.csv`` (timestamp, p xyz, q wxyz) when there is no
``state_groundtruth_estimate0/``.

A recording of ``nanoflie record`` carries ``mav0/recording.yaml``; until the recorder has
finished it says ``complete: false``. Such an incomplete recording (a killed ``record``) loads
with the warning "incomplete recording, N frames usable": every stream is cut to the prefix the
IMU and the ground truth both cover, and :attr:`EurocDataset.complete` is False. Without the
manifest (a published dataset) ``complete`` is None.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from nanoflie.analysis.trajectory import (
    EurocState,
    check_stamp_ns,
    read_euroc_groundtruth,
    read_text_lines,
)
from nanoflie.core.config import short_repr
from nanoflie.core.errors import ScenarioError

logger = logging.getLogger(__name__)

RECORDING_MANIFEST = "recording.yaml"  # under mav0/, written by ``nanoflie record``
SCENARIO_FILE = "scenario.yaml"  # under mav0/: the scenario ``nanoflie record`` flew

@dataclass(frozen=True)
class ImageStream:
    """Frames of a camera or depth folder: ``(t_ns, path)``, oldest first."""

    t_ns: np.ndarray  # (N,) int64
    paths: tuple[Path, ...]
    yaml_path: Path | None
    missing: int = 0  # frames data.csv lists whose image is absent (skipped)

    @property
    def frames(self) -> list[tuple[int, Path]]:
        return [(int(t), p) for t, p in zip(self.t_ns, self.paths, strict=True)]

    @property
    def t(self) -> np.ndarray:
        return self.t_ns * 1e-9

    def __len__(self) -> int:
        return len(self.paths)


@dataclass(frozen=True)
class ImuSeries:
    t_ns: np.ndarray  # (N,) int64
    gyro_B_rad_s: np.ndarray  # (N, 3)
    acc_B_m_s2: np.ndarray  # (N, 3)

    @property
    def t(self) -> np.ndarray:
        return self.t_ns * 1e-9


@dataclass(frozen=True)
class BaroSeries:
    t_ns: np.ndarray
    pressure_pa: np.ndarray
    temperature_c: np.ndarray
    asl_m: np.ndarray

    @property
    def t(self) -> np.ndarray:
        return self.t_ns * 1e-9


@dataclass(frozen=True)
class AttitudeSeries:
    t_ns: np.ndarray
    q_WtoB_wxyz: np.ndarray  # (N, 4)
    rpy_deg: np.ndarray  # (N, 3) roll, pitch, yaw

    @property
    def t(self) -> np.ndarray:
        return self.t_ns * 1e-9


@dataclass(frozen=True)
class EurocDataset:
    root: Path  # the mav0 folder
    cam0: ImageStream | None
    imu: ImuSeries | None
    groundtruth: EurocState | None
    baro: BaroSeries | None
    baro_ref: BaroSeries | None
    attitude: AttitudeSeries | None
    depth: ImageStream | None
    cam0_T_BS: np.ndarray | None  # (4, 4), p_B = T_BS p_C
    complete: bool | None = None  # the manifest's word; None: no manifest (not ours)

    @property
    def camera_yaml(self) -> Path | None:
        return self.cam0.yaml_path if self.cam0 is not None else None

    def camera(self):
        """The cam0 camera model (FOV for nanoflie recordings, pinhole-radtan for EuRoC)."""
        from nanoflie.core.geometry.camera_yaml import load_camera_yaml

        if self.camera_yaml is None:
            raise ScenarioError("the dataset has no cam0/sensor.yaml (nor a TUM-VI "
                                "camchain.yaml)", file=str(self.root))
        return load_camera_yaml(self.camera_yaml)


def read_csv_rows(path: Path, n_cols: int, what: str) -> tuple[np.ndarray, list[list[str]]]:
    """Integer-ns first column and the remaining cells as strings; ``#`` lines skipped."""
    text = read_text_lines(path, what)
    stamps: list[int] = []
    rows: list[list[str]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        cells = [c.strip() for c in s.split(",")]
        if len(cells) != n_cols:
            raise ScenarioError(f"line {lineno}: expected {n_cols} comma-separated values "
                                f"({what}), got {len(cells)}", file=str(path))
        try:
            stamp = int(cells[0])
        except ValueError:
            raise ScenarioError(f"line {lineno}: timestamp {short_repr(cells[0])} is not an "
                                "integer in nanoseconds", file=str(path)) from None
        check_stamp_ns(stamp, stamps[-1] if stamps else None, path, lineno)
        stamps.append(stamp)
        rows.append(cells[1:])
    return np.asarray(stamps, dtype=np.int64), rows


def _numeric(path: Path, n_cols: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    stamps, rows = read_csv_rows(path, n_cols, what)
    try:
        values = np.array(rows, dtype=float).reshape(len(rows), n_cols - 1)
    except ValueError as exc:
        raise ScenarioError(f"non-numeric value in {what}: {exc}", file=str(path)) from None
    bad = np.flatnonzero(~np.isfinite(values).all(axis=1))
    if len(bad):
        raise ScenarioError(f"{len(bad)} row(s) with a NaN or infinite value ({what}), the first "
                            f"at timestamp {int(stamps[bad[0]])}", file=str(path))
    return stamps, values


def _images(folder: Path, what: str) -> ImageStream | None:
    csv = folder / "data.csv"
    if not csv.exists():
        return None
    stamps, rows = read_csv_rows(csv, 2, f"{what}: timestamp, filename")
    paths = [_frame_path(folder, r[0], csv) for r in rows]
    present = np.array([_is_file(p) for p in paths], dtype=bool)
    missing = int(np.count_nonzero(~present))
    if missing:
        first = next(p for p, ok in zip(paths, present, strict=True) if not ok)
        logger.warning("%s: %d of %d listed frames have no image (e.g. %s); skipping them",
                       csv, missing, len(paths), first.name)
    kept = tuple(p for p, ok in zip(paths, present, strict=True) if ok)
    yaml_path = folder / "sensor.yaml"
    return ImageStream(stamps[present], kept, yaml_path if yaml_path.exists() else None,
                       missing)


def first_frame_shape(stream: ImageStream) -> tuple[int, ...]:
    """``image.shape`` of the stream's first frame (rows, cols[, channels]), to check a camera
    model's ``width`` x ``height`` against before any frame is fed."""
    import cv2

    if not len(stream):
        raise ScenarioError("the stream has no frames", file=str(stream.yaml_path or ""))
    image = cv2.imread(str(stream.paths[0]), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ScenarioError("cannot read the image", file=str(stream.paths[0]))
    return tuple(image.shape)


def _frame_path(folder: Path, name: str, csv: Path) -> Path:
    """``folder/data/name`` for a listed file name; one that leaves the folder is refused."""
    rel = Path(name)
    if not name or "\x00" in name or rel.is_absolute() or ".." in rel.parts:
        raise ScenarioError(f"file name {short_repr(name)} is not inside {folder.name}/data/",
                            file=str(csv))
    return folder / "data" / rel


def _is_file(path: Path) -> bool:
    try:
        return path.is_file()
    except (OSError, ValueError):  # a name too long for the file system, say
        return False


def _baro(folder: Path) -> BaroSeries | None:
    csv = folder / "data.csv"
    if not csv.exists():
        return None
    t, v = _numeric(csv, 4, "timestamp, pressure, temperature, asl")
    return BaroSeries(t, v[:, 0], v[:, 1], v[:, 2])


CAMCHAIN_PLACES = ("camchain.yaml", "../camchain.yaml", "../dso/camchain.yaml")  # from mav0/


def find_camchain(root: Path) -> Path | None:
    """TUM-VI's Kalibr ``camchain.yaml`` for a cam0 without ``sensor.yaml``: in ``mav0/``, the
    sequence folder or its ``dso/`` folder (where TUM-VI's EuRoC export has it)."""
    for rel in CAMCHAIN_PLACES:
        path = root / rel
        if path.is_file():
            return path.resolve()
    return None


def _mocap_groundtruth(csv: Path) -> EurocState:
    """TUM-VI's ``mocap0/data.csv`` (timestamp, p xyz, q wxyz) as ground truth (no v, biases)."""
    from nanoflie.analysis.trajectory import Trajectory

    t_ns, v = _numeric(csv, 8, "timestamp, p xyz, q wxyz")
    n = len(t_ns)
    z = np.zeros((n, 3))
    return EurocState(Trajectory(t_ns * 1e-9, v[:, 0:3], v[:, 3:7]), z, z.copy(), z.copy(), t_ns)


def _cam_T_BS(cam_dir: Path, sensor: Path | None = None) -> np.ndarray | None:
    from nanoflie.core.geometry.camera_yaml import load_camera_calibration

    sensor = cam_dir / "sensor.yaml" if sensor is None else sensor
    if sensor.exists():
        calibration = load_camera_calibration(sensor)
        if calibration.T_BS is not None:
            return calibration.T_BS
    extra = cam_dir / "T_BS.yaml"
    if not extra.exists():
        return None
    from nanoflie.core.config import load_yaml, read_text_file
    from nanoflie.core.geometry.camera_yaml import strip_opencv_header

    doc = load_yaml(strip_opencv_header(read_text_file(extra, "T_BS file")), file=str(extra))
    try:
        T = np.array(doc["T_BS"]["data"], dtype=float).reshape(4, 4)
    except (TypeError, KeyError, ValueError) as exc:
        raise ScenarioError(f"expected T_BS: {{rows: 4, cols: 4, data: [16 numbers]}} ({exc})",
                            file=str(extra), key="T_BS") from None
    return T


def recording_complete(root: Path) -> bool | None:
    """What ``root/recording.yaml`` says: True once ``nanoflie record`` finished, False while
    it was still recording (or was killed); None if there is no manifest."""
    import yaml

    path = root / RECORDING_MANIFEST
    if not path.is_file():
        return None
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return False  # unreadable: treat as not finished
    return isinstance(doc, dict) and doc.get("complete") is True


def _cut(series, t_end: int):
    """``series`` without its samples after ``t_end`` (ns)."""
    if series is None:
        return None
    keep = np.asarray(series.t_ns) <= t_end
    if isinstance(series, EurocState):
        idx = np.flatnonzero(keep)
        return EurocState(series.traj.subset(idx), series.v[idx], series.bw[idx],
                          series.ba[idx], series.t_ns[idx])
    if isinstance(series, ImageStream):
        kept = tuple(p for p, ok in zip(series.paths, keep, strict=True) if ok)
        return dataclasses.replace(series, t_ns=series.t_ns[keep], paths=kept)
    arrays = {f.name: getattr(series, f.name)[keep] for f in dataclasses.fields(series)}
    return dataclasses.replace(series, **arrays)


def _usable_prefix(ds: EurocDataset) -> EurocDataset:
    """An incomplete recording cut to the time the IMU and the ground truth both reach."""
    streams = [s for s in (ds.imu, ds.groundtruth) if s is not None]
    t_end = min((int(s.t_ns[-1]) if len(s.t_ns) else -1 for s in streams),
                default=np.iinfo(np.int64).max)  # neither: every listed frame was written whole
    fields = ("cam0", "imu", "groundtruth", "baro", "baro_ref", "attitude", "depth")
    cut = dataclasses.replace(ds, **{f: _cut(getattr(ds, f), t_end) for f in fields})
    frames = cut.cam0 if cut.cam0 is not None else cut.depth
    n = len(frames) if frames is not None else 0
    logger.warning("%s: incomplete recording, %d frames usable (the recorder did not finish; "
                   "every stream is cut to the %.3f s that IMU and ground truth cover)",
                   ds.root, n, max(t_end, 0) * 1e-9 if streams else float("nan"))
    return cut


def load_euroc(path: str | Path) -> EurocDataset:
    """Read a EuRoC-layout dataset (see the module docstring)."""
    path = Path(path)
    root = path / "mav0" if (path / "mav0").is_dir() else path
    if not root.is_dir():
        raise ScenarioError("no such dataset folder (expected DIR/mav0/ or mav0/ itself)",
                            file=str(path))
    cam0 = _images(root / "cam0", "cam0")
    if cam0 is not None and cam0.yaml_path is None:  # TUM-VI: the calibration is camchain.yaml
        cam0 = dataclasses.replace(cam0, yaml_path=find_camchain(root))
    imu = None
    if (root / "imu0/data.csv").exists():
        t, v = _numeric(root / "imu0/data.csv", 7, "timestamp, gyro xyz, accel xyz")
        imu = ImuSeries(t, v[:, 0:3], v[:, 3:6])
    gt_csv = root / "state_groundtruth_estimate0/data.csv"
    groundtruth = read_euroc_groundtruth(gt_csv) if gt_csv.exists() else None
    if groundtruth is None and (root / "mocap0/data.csv").exists():  # TUM-VI
        groundtruth = _mocap_groundtruth(root / "mocap0/data.csv")
    attitude = None
    if (root / "attitude0/data.csv").exists():
        t, v = _numeric(root / "attitude0/data.csv", 8, "timestamp, q wxyz, roll, pitch, yaw")
        attitude = AttitudeSeries(t, v[:, 0:4], v[:, 4:7])
    if cam0 is None and imu is None and groundtruth is None:
        raise ScenarioError("no cam0/, imu0/ or state_groundtruth_estimate0/ data.csv found",
                            file=str(root))
    ds = EurocDataset(
        root=root,
        cam0=cam0,
        imu=imu,
        groundtruth=groundtruth,
        baro=_baro(root / "baro0"),
        baro_ref=_baro(root / "baro_ref0"),
        attitude=attitude,
        depth=_images(root / "depth0", "depth0"),
        cam0_T_BS=_cam_T_BS(root / "cam0", cam0.yaml_path) if cam0 is not None else None,
        complete=recording_complete(root),
    )
    return _usable_prefix(ds) if ds.complete is False else ds
