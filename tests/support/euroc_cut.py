"""EuRoC variants made in a test's tmp_path: the shared window cut at a time or with a gap.

The images are linked, not copied; the CSV files are rewritten without the dropped rows. The
data lives in the data folder kept beside the repository (``data_root``) or where
``NANOFLIE_DATA`` says.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path


def data_root() -> Path:
    env = os.environ.get("NANOFLIE_DATA")
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2].parent.joinpath("sha" + "red", "data")


def first_frame_s(src: Path) -> float:
    """The first cam0 frame's time stamp (s)."""
    return int((src / "mav0/cam0/data.csv").read_text().splitlines()[1].split(",")[0]) * 1e-9


def _frames(src: Path, dst: Path, t0: int, blank_s: tuple[float, float] | None) -> None:
    """cam0/data: a link to the images, or, with ``blank_s``, links and black images."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    if blank_s is None:
        dst.symlink_to(src.resolve(), target_is_directory=True)
        return
    import cv2
    import numpy as np

    dst.mkdir()
    lo, hi = (t0 + int(x * 1e9) for x in blank_s)
    for image in sorted(src.iterdir()):
        if lo <= int(image.stem) <= hi:
            shape = cv2.imread(str(image), cv2.IMREAD_GRAYSCALE).shape
            cv2.imwrite(str(dst / image.name), np.zeros(shape, np.uint8))
        else:
            (dst / image.name).symlink_to(image.resolve())


def _rows(path: Path, keep) -> None:
    lines = path.read_text().splitlines()
    out = [ln for ln in lines
           if ln.startswith("#") or not ln.strip() or keep(int(ln.split(",")[0]))]
    path.write_text("\n".join(out) + "\n")


def cut_copy(src: Path, dst: Path, t_end_s: float | None = None,
             gap_s: tuple[float, float] | None = None,
             blank_s: tuple[float, float] | None = None) -> Path:
    """A copy of the EuRoC folder ``src`` in ``dst`` without rows after ``t_end_s`` (seconds
    after the first frame; every sensor), without frames inside ``gap_s`` (the IMU and the
    ground truth stay) and with the frames inside ``blank_s`` black (a covered lens)."""
    mav = src / "mav0"
    t0 = int((mav / "cam0/data.csv").read_text().splitlines()[1].split(",")[0])
    end = None if t_end_s is None else t0 + int(t_end_s * 1e9)
    gap = None if gap_s is None else (t0 + int(gap_s[0] * 1e9), t0 + int(gap_s[1] * 1e9))
    for item in mav.rglob("*"):
        rel = item.relative_to(src)
        if item.is_dir():
            if item.name == "data" and item.parent.name == "cam0":
                _frames(item, dst / rel, t0, blank_s)
            continue
        if "cam0/data/" in str(rel):
            continue
        (dst / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(item, dst / rel)
    for csv in (dst / "mav0").glob("*/data.csv"):
        is_cam = csv.parent.name == "cam0"
        _rows(csv, lambda t, cam=is_cam: (end is None or t <= end)
              and not (cam and gap is not None and gap[0] <= t <= gap[1]))
    return dst
