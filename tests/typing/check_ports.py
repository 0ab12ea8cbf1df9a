"""Checked by mypy (``make lint``), never run: the loop's parts conform to the ports.

Each function takes the concrete part and returns it as its port; mypy rejects the return when
the part lacks a method or a method's signature does not match the protocol's.
"""

from __future__ import annotations

from nanoflie.control.position import ThesisPositionController
from nanoflie.control.predictive import PredictivePositionController
from nanoflie.core.ports import Clock, FlightSource, PositionController, TruthFeed, VehicleLink
from nanoflie.crtp.modern import ServiceView
from nanoflie.crtp.service import CrtpService
from nanoflie.flight.hil import CflibLink, PoseTruth, StreamTruth
from nanoflie.flight.loop import SimClock, SimLink, SimTruth, WallClock
from nanoflie.pose_sources.kinect import KinectFlightSource
from nanoflie.pose_sources.mocap import MocapFlightSource
from nanoflie.pose_sources.vislam import VislamFlightSource
from nanoflie.sim.crazyflie import SimCrazyflie
from nanoflie.sim.fast_step import SteppedVehicle


def sim_clock(c: SimClock) -> Clock:
    return c


def wall_clock(c: WallClock) -> Clock:
    return c


def sim_link(link: SimLink) -> VehicleLink:
    return link


def cflib_link(link: CflibLink) -> VehicleLink:
    return link


def sim_truth(t: SimTruth) -> TruthFeed:
    return t


def stream_truth(t: StreamTruth) -> TruthFeed:
    return t


def pose_truth(t: PoseTruth) -> TruthFeed:
    return t


def mocap_source(s: MocapFlightSource) -> FlightSource:
    return s


def kinect_source(s: KinectFlightSource) -> FlightSource:
    return s


def vislam_source(s: VislamFlightSource) -> FlightSource:
    return s


def thesis_pid(c: ThesisPositionController) -> PositionController:
    return c


def predictive(c: PredictivePositionController) -> PositionController:
    return c


def crtp_service(s: CrtpService) -> ServiceView:
    return s


def stepped_vehicle(v: SimCrazyflie) -> SteppedVehicle:
    return v
