# Paper Sec. IV-B, outdoor experiment: CubiX tied to two trees by 4 wires (two per
# tree) moves from the left tree to the right one, y from -0.5 m to +0.5 m, driven
# by direct tension commands (4 wires: an underactuated, self-levelling pendulum).
#
# The hanging moves give the position (`to: {position}`): the tensions that hold the
# cube there are its static equilibrium (force and moment balance with the tilt the
# cube takes), computed by `check` and again when the step starts, then ramped to
# (docs/planning.md). For this geometry (trees 3 m apart, wires tied 1.5 m up on the
# side of each trunk facing +-x) `check` reports, at y = -0.6 m, z = 0.45 m: the
# left pair 20.16 N, the right pair 14.52 N, rolled 12.2 degrees toward the tree
# that pulls harder; at y = +0.6 m the two swap. Ramping between them walks the cube
# across. Those numbers written as `targets: {left_w: 20.16, ...}` are the same
# mission (the form the last two steps use: resting on the ground is no hanging
# equilibrium, so setting down and slackening give tensions below the weight).
# A small wire-speed damping (control.tension_damping) keeps the pendulum from swinging.
name: outdoor_trees
description: "4 wires on two trees; move from the left tree to the right by tension commands"
robot: cubix
backend: sim
seed: 0
control:
  tension_damping: 15.0   # N s/m; 0 = the paper's pure tension commands

environment:
  ground: {height: 0.0, friction: 0.6}
  trees:
    - name: left_tree
      position: [0.0, -1.5]
      radius: 0.15
      height: 6.0
      anchors:
        - {name: east, height: 1.5, toward: [1.0, -1.5]}
        - {name: west, height: 1.5, toward: [-1.0, -1.5]}
    - name: right_tree
      position: [0.0, 1.5]
      radius: 0.15
      height: 6.0
      anchors:
        - {name: east, height: 1.5, toward: [1.0, 1.5]}
        - {name: west, height: 1.5, toward: [-1.0, 1.5]}

start:
  position: [0.0, -0.5, 0.13]   # resting on the ground near the left tree
  rpy_deg: [0.0, 0.0, 0.0]

# Upper exit points only: the two +y exits go to the right tree, the -y exits left.
wires:
  - {name: right_e, winch: 0, anchor: right_tree.east}
  - {name: right_w, winch: 1, anchor: right_tree.west}
  - {name: left_w, winch: 2, anchor: left_tree.west}
  - {name: left_e, winch: 3, anchor: left_tree.east}

steps:
  - attach_anchor: {name: tie_wires, wires: all, slack: 0.05}
  - tension_up: {name: take_up_slack, wires: all, tension: 8.0, timeout: 30}
  - tension:
      name: lift_off
      to: {position: [0.0, -0.6, 0.45]}   # left pair 20.16 N, right pair 14.52 N
      ramp: 4.0
      hold: 4.0
  - tension:
      name: traverse_to_right_tree
      to: {position: [0.0, 0.6, 0.45]}    # the two pairs swap
      ramp: 12.0
      hold: 5.0
      expect: {position: [0.0, 0.6, 0.45], tolerance: 0.1}
  - tension:
      name: set_down                      # below the weight: down onto the ground
      targets: {left_w: 11.3, left_e: 11.3, right_e: 17.0, right_w: 17.0}
      ramp: 4.0
      hold: 3.0
  - tension:
      name: slacken
      targets: {left_w: 6.0, left_e: 6.0, right_e: 6.0, right_w: 6.0}
      ramp: 2.0
      hold: 1.0
