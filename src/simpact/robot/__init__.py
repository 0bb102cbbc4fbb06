"""A real robot: RealSense capture (``realsense``), camera-to-robot calibration with a ChArUco board
(``calibration``), and a Franka arm as a World behind a safety layer (``franka``, ``safety``).

Each heavy dependency sits behind an extra (``simpact[realsense]``, ``simpact[calibration]``,
``simpact[franka]``) and is imported only inside the function that needs it; docs/real_robot.md walks from
unboxing to the first push.
"""
