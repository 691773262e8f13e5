# Planned by `cubix-mission plan` from missions/three_trees.yaml: 8 wires, worst
# capacity margin 17.2 N over the task's poses (docs/planning.md).
name: three_trees
description: '8 wires to three trees and their branches: lift off the ground and cross the clearing
  under pose control'
robot: cubix
backend: sim
seed: 0
control:
  gains:
    # twice the default drum damping: the trees' long, shallow wires otherwise let
    # the drum-on-wire mode settle into a 5-7 Hz slack/snap limit cycle in `back` on
    # the nominal plant (16 mm RMS, seed 2; docs/simulator.md)
    wire_damping: 300.0
environment:
  trees:
  - name: oak
    position: [1.6, 0.0]
    radius: 0.2
    height: 8.0
    anchors:
    - name: band
      height: [0.05, 2.5]
    - name: band_w0
      height: 0.6805
      toward: [0.025, 0.05]
    - name: band_w3
      height: 0.05
      toward: [0.025, 0.05]
    - name: band_w4
      height: 2.5
      toward: [0.025, 0.05]
  - name: beech
    position: [-0.8, 1.4]
    radius: 0.15
    height: 8.0
    anchors:
    - name: band
      height: [0.05, 2.5]
    - name: band_w1
      height: 0.05
      toward: [0.025, 0.05]
    - name: band_w5
      height: 0.6671
      toward: [0.025, 0.05]
  - name: pine
    position: [-0.8, -1.4]
    radius: 0.15
    height: 8.0
    anchors:
    - name: band
      height: [0.05, 2.5]
    - name: band_w2
      height: 0.05
      toward: [0.025, 0.05]
    - name: band_w7
      height: 0.6625
      toward: [0.025, 0.05]
  anchors:
  - name: oak_branch
    kind: measured
    position: [1.2, 0.1, 3.2]
  - name: beech_branch
    kind: measured
    position: [-0.6, 1.0, 3.0]
  - name: pine_branch
    kind: measured
    position: [-0.5, -1.1, 3.1]
start:
  position: [0.0, 0.0, 0.13]
steps:
- attach_anchor: {name: tie_wires, wires: all}
- tension_up: {name: take_up_slack, wires: all, tension: 10.0}
- move:
    name: lift
    to:
      position: [0.0, 0.0, 0.6]
    duration: 6.0
- move:
    name: toward_oak
    to:
      position: [0.3, 0.0, 0.7]
    duration: 5.0
- move:
    name: across
    to:
      position: [-0.2, 0.2, 0.6]
    duration: 7.0
- move:
    name: back
    to:
      position: [0.0, 0.0, 0.6]
    duration: 5.0
- hold: {name: hold, duration: 2.0}
wires:
- {winch: 0, anchor: oak.band_w0}
- {winch: 1, anchor: beech.band_w1}
- {winch: 2, anchor: pine.band_w2}
- {winch: 3, anchor: oak.band_w3}
- {winch: 4, anchor: oak.band_w4}
- {winch: 5, anchor: beech.band_w5}
- {winch: 6, anchor: pine_branch}
- {winch: 7, anchor: pine.band_w7}
