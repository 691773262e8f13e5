# Paper Sec. IV-A: 8 wires in a 1 m x 1 m x 1 m frame; CubiX hooks a 1.0 kg box
# from the ground and lifts it onto a platform 0.45 m higher, under pose control
# (spline references, PID + gravity compensation, tension QP, winch compensation).
#
# Wire layout: cubix_mission.layouts.frame_8wire_layout (the wrench-closed
# assignment with the largest capacity margin, see docs/layouts.md): the upper
# exit points go down to the bottom corners of their own quadrant, the lower
# exit points go up to the top corners a quarter turn away.
name: frame_8wire
description: "8 wires in a 1 m frame: lift a 1.0 kg box 0.45 m onto a platform"
robot: cubix
backend: sim
seed: 0

environment:
  frames:
    - {name: frame, origin: [0.0, 0.0, 0.0], size: [1.0, 1.0, 1.0]}
  platforms:
    - {name: platform, center: [0.0, 0.3, 0.45], size: [0.4, 0.3]}
  payloads:
    - {name: box, position: [0.0, -0.22, 0.075], size: [0.15, 0.15, 0.15], mass: 1.0}

start:
  position: [0.0, 0.0, 0.13]   # resting on the ground between the box and the platform
  rpy_deg: [0.0, 0.0, 0.0]

wires:
  - {winch: 0, anchor: frame.bottom_px_py}
  - {winch: 1, anchor: frame.bottom_nx_py}
  - {winch: 2, anchor: frame.bottom_nx_ny}
  - {winch: 3, anchor: frame.bottom_px_ny}
  - {winch: 4, anchor: frame.top_nx_py}
  - {winch: 5, anchor: frame.top_px_py}
  - {winch: 6, anchor: frame.top_px_ny}
  - {winch: 7, anchor: frame.top_nx_ny}

steps:
  - attach_anchor: {name: tie_wires, wires: all}
  - tension_up: {name: take_up_slack, wires: all, tension: 10.0}
  - move:
      name: lift_off
      to: {position: [0.0, 0.0, 0.30]}
      duration: 3.0
  - move:
      name: over_the_box
      to: {position: [0.0, -0.22, 0.40]}
      duration: 3.0
  - move:
      name: down_to_hook
      to: {position: [0.0, -0.22, 0.305]}
      duration: 2.0
  - attach_payload: {name: hook_box, payload: box, max_distance: 0.03}
  - move:
      name: lift_box
      via:
        - {position: [0.0, -0.22, 0.60]}
      to: {position: [0.0, 0.0, 0.775]}
      duration: 6.0
  - move:
      name: over_the_platform
      to: {position: [0.0, 0.2, 0.775]}
      duration: 3.0
  - move:
      name: set_box_down
      to: {position: [0.0, 0.2, 0.752]}
      duration: 1.5
  - release_payload: {name: unhook_box}
  - move:
      name: clear_the_box
      to: {position: [0.0, 0.0, 0.70]}   # stay above the platform's edge
      duration: 2.5
  - move:
      name: back_to_centre
      to: {position: [0.0, 0.0, 0.45]}
      duration: 2.5
  - hold: {name: hold, duration: 2.0}
