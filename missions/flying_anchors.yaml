# Paper Sec. IV-C, wire deployment by flying anchors: two drones carry the ends of two
# wires round two pillars hanging from the ceiling (350 mm x 700 mm, AprilTags on
# their faces), CubiX tensions up, moves up and down and left and right by direct
# tension commands, sets down, the wires are released and unwound, the drones land.
#
# Geometry. The pillars hang from a 2.6 m ceiling down to 0.6 m, 1.4 m either side of
# the cube, which starts on the ground yawed 45 deg so that its exits 0 and 2 face
# them. Each wire is wrapped at 1.7 m, one full turn plus 40 deg of crossing,
# counter-clockwise seen from above; the anchor is the corner of the pillar the wire
# coming from the cube first touches: [0.175, 1.05, 1.7] and [-0.175, -1.05, 1.7].
# At most about 4.8 m of the 5.3 m on a drum is paid out (wire to the pillar, one
# and a bit turns of 2.1 m, the tail to the drone).
#
# Tensions. With two wires the cube is a pendulum; each tension pair below is the
# static equilibrium (force and moment balance of the 4.5 kg body, CoM 10 mm below
# the centre) of a position, computed for these anchors (docs/flying-anchors.md):
#   28.58 / 28.58 N -> (0, 0, 0.55) m      32.38 / 32.38 N -> (0, 0, 0.80) m (up)
#   27.21 / 27.21 N -> (0, 0, 0.40) m      (down)
#   23.90 (w_a) / 32.22 (w_b) N -> (-0.04, -0.25, 0.55) m (left, towards pillar_b)
#   32.22 (w_a) / 23.90 (w_b) N -> ( 0.04,  0.25, 0.55) m (right, towards pillar_a)
# The vertical swing of this pendulum (about 16 N/m on 4.5 kg, a 3.3 s period) is
# damped by a wire-speed damping on the direct tension commands (tension_damping).
name: flying_anchors
description: "Two flying anchors wrap two wires round two ceiling pillars; CubiX moves on them"
robot: cubix
backend: sim
seed: 0
max_duration: 900

control:
  payout_tension: 0.15         # back-tension on the drones while they carry the wires [N]
  tension_damping: 20.0        # N s/m on the wire speeds: damps the swing

environment:
  ground: {height: 0.0, friction: 0.6}
  ceiling: 2.6
  pillars:
    - name: pillar_a
      position: [0.0, 1.4]
      size: [0.35, 0.70]
      z_bottom: 0.6
      z_top: 2.6
      tags:
        - {id: 0, face: "+x", size: 0.12, height: 1.77}
        - {id: 1, face: "-x", size: 0.12, height: 1.77}
        - {id: 2, face: "+y", size: 0.12, height: 1.77}
        - {id: 3, face: "-y", size: 0.12, height: 1.77}
    - name: pillar_b
      position: [0.0, -1.4]
      size: [0.35, 0.70]
      z_bottom: 0.6
      z_top: 2.6
      tags:
        - {id: 4, face: "+x", size: 0.12, height: 1.77}
        - {id: 5, face: "-x", size: 0.12, height: 1.77}
        - {id: 6, face: "+y", size: 0.12, height: 1.77}
        - {id: 7, face: "-y", size: 0.12, height: 1.77}

start:
  position: [0.0, 0.0, 0.13]   # resting on the ground
  rpy_deg: [0.0, 0.0, 45.0]

wires:
  - {name: w_a, winch: 0, anchor: pillar_a}   # deployed by d_a round pillar_a
  - {name: w_b, winch: 2, anchor: pillar_b}

drones:
  - name: d_a
    link: {type: sim}
    start: {position: [0.5, 0.4, 0.0], yaw_deg: 90}
    carries: w_a
    camera: {latency: 0.1}
  - name: d_b
    link: {type: sim}
    start: {position: [-0.5, -0.4, 0.0], yaw_deg: -90}
    carries: w_b
    camera: {latency: 0.1}

steps:
  - parallel:
      name: deploy_both
      steps:
        - deploy_anchor:
            name: deploy_a
            drone: d_a
            wire: w_a
            height: 1.7
            turns: 1
            crossing_deg: 40
            clearance: 0.4
            on_failure: retry
            retries: 1
        - deploy_anchor:
            name: deploy_b
            drone: d_b
            wire: w_b
            height: 1.7
            turns: 1
            crossing_deg: 40
            clearance: 0.4
            on_failure: retry
            retries: 1
  - tension_up: {name: tension_up, wires: all, tension: 8.0, max_reel_in: 0.5, timeout: 40}
  - tension: {name: lift_off, targets: {w_a: 28.58, w_b: 28.58}, ramp: 6.0, hold: 5.0}
  - tension: {name: up, targets: {w_a: 32.38, w_b: 32.38}, ramp: 4.0, hold: 5.0}
  - tension: {name: down, targets: {w_a: 27.21, w_b: 27.21}, ramp: 6.0, hold: 5.0}
  - tension: {name: centre, targets: {w_a: 28.58, w_b: 28.58}, ramp: 3.0, hold: 4.0}
  - tension: {name: left, targets: {w_a: 23.90, w_b: 32.22}, ramp: 5.0, hold: 5.0}
  - tension: {name: right, targets: {w_a: 32.22, w_b: 23.90}, ramp: 8.0, hold: 5.0}
  - tension: {name: back_to_centre, targets: {w_a: 28.58, w_b: 28.58}, ramp: 4.0, hold: 4.0}
  - tension: {name: set_down, targets: {w_a: 18.0, w_b: 18.0}, ramp: 4.0, hold: 2.0}
  - tension: {name: slacken, targets: {w_a: 5.0, w_b: 5.0}, ramp: 2.0, hold: 1.0}
  - parallel:
      name: release_both
      steps:
        - release_anchor: {name: release_a, drone: d_a, wire: w_a}
        - release_anchor: {name: release_b, drone: d_b, wire: w_b}
  - parallel:
      name: land_both
      steps:
        - land: {name: land_a, drone: d_a}
        - land: {name: land_b, drone: d_b}
