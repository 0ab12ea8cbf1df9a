"""MJCF models of the Crazyflie vehicles and the rooms they fly in (``dm_control.mjcf``).

>>> from nanoflie.models import build_world, vehicle_body_name
>>> root = build_world("crazyflie1_camera", "mocap_lab", start_pos=(0, 0, 0))
>>> physics = mjcf.Physics.from_mjcf_model(root)   # or mujoco.MjModel.from_xml_string(
...     root.to_xml_string(), root.get_assets())

Names in the compiled world: free body ``vehicle_body_name()`` (``"cf/"``), site ``cf/imu``,
sensors ``cf/gyro`` / ``cf/accel``, rotor sites ``cf/rotor1..4`` (M1 front-right, M2 rear-right,
M3 rear-left, M4 front-left), thrust actuators ``cf/thrust1..4`` (ctrl = N along the rotor
axis), onboard camera ``cf/pal``, world cameras ``chase`` and ``overview``.
"""
