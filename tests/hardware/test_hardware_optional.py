"""Missing optional hardware packages give a one-line install hint."""

from __future__ import annotations

import sys

import pytest

from nanoflie.core.errors import LinkError
from nanoflie.hardware._optional import MissingDependencyError, require

pytestmark = pytest.mark.unit


@pytest.fixture
def hide(monkeypatch):
    def _hide(*names: str) -> None:
        for name in names:
            monkeypatch.setitem(sys.modules, name, None)  # import now raises ImportError

    return _hide


def test_qualisys_without_qtm_rt(hide):
    hide("qtm_rt")
    from nanoflie.hardware.mocap import QualisysSource

    with pytest.raises(MissingDependencyError) as info:
        QualisysSource("127.0.0.1")
    msg = str(info.value)
    assert "pip install nanoflie[hw] (qtm-rt)" in msg and "\n" not in msg


def test_joystick_without_pygame(hide):
    hide("pygame")
    from nanoflie.hardware.joystick import PygameJoystick

    with pytest.raises(MissingDependencyError, match=r"pip install nanoflie\[hw\] \(pygame\)"):
        PygameJoystick()


def test_kinect_without_freenect(hide):
    hide("freenect")
    from nanoflie.hardware.kinect import KinectSource

    with pytest.raises(MissingDependencyError, match=r"pip install nanoflie\[hw\] \(freenect\)"):
        KinectSource()


def test_cflib_vehicle_without_cflib(hide):
    hide("cflib", "cflib.crtp")
    from nanoflie.hardware.crazyflie import CflibVehicle

    with pytest.raises(MissingDependencyError, match=r"\(cflib\)"):
        CflibVehicle("udp://127.0.0.1:1").connect()


def test_the_hint_error_is_a_link_error_and_an_import_error(hide):
    hide("no_such_module_xyz")
    with pytest.raises(LinkError):
        require("no_such_module_xyz", "xyz")
    with pytest.raises(ImportError):
        require("no_such_module_xyz", "xyz")
