# Planned by `cubix-mission plan` from missions/pillar_hall.yaml: 8 wires, worst
# capacity margin 39.0 N over the task's poses (docs/planning.md).
name: pillar_hall
description: 'A hall with hooks under the ceiling, points on the floor and two pillars hanging
  from the ceiling: two drones wrap the wires the fixed points cannot give, then lift and turn'
robot: cubix
backend: sim
seed: 0
max_duration: 1500
environment:
  ground: {height: 0.0, friction: 0.6}
  ceiling: 2.6
  anchors:
  - name: hook_a
    kind: hook
    position: [1.3, -1.0, 2.5]
  - name: hook_b
    kind: hook
    position: [1.3, 1.0, 2.5]
  - name: hook_c
    kind: hook
    position: [0.2, -1.4, 2.5]
  - name: hook_d
    kind: hook
    position: [0.2, 1.4, 2.5]
  - name: floor_a
    kind: measured
    position: [1.3, -1.0, 0.1]
  - name: floor_b
    kind: measured
    position: [1.3, 1.0, 0.1]
  - name: floor_c
    kind: measured
    position: [-0.7, -1.3, 0.1]
  - name: floor_d
    kind: measured
    position: [-0.7, 1.3, 0.1]
  pillars:
  - name: pillar_w
    position: [-1.4, 0.9]
    size: [0.35, 0.7]
    z_bottom: 0.6
    z_top: 2.6
    anchor_heights: [1.4, 2.0]
    tags:
    - {id: 0, face: +x, size: 0.12, height: 1.77}
    - {id: 1, face: -x, size: 0.12, height: 1.77}
    - {id: 2, face: +y, size: 0.12, height: 1.77}
    - {id: 3, face: -y, size: 0.12, height: 1.77}
  - name: pillar_s
    position: [-1.4, -0.9]
    size: [0.35, 0.7]
    z_bottom: 0.6
    z_top: 2.6
    anchor_heights: [1.4, 2.0]
    tags:
    - {id: 4, face: +x, size: 0.12, height: 1.77}
    - {id: 5, face: -x, size: 0.12, height: 1.77}
    - {id: 6, face: +y, size: 0.12, height: 1.77}
    - {id: 7, face: -y, size: 0.12, height: 1.77}
start:
  position: [0.0, 0.0, 0.13]
steps:
- attach_anchor: {name: tie_wires, wires: all}
- deploy_anchor: {name: deploy_w5, drone: d_w5, wire: w5, height: 1.7, turns: 1.0, crossing_deg: 40.0,
    direction: ccw}
- deploy_anchor: {name: deploy_w6, drone: d_w6, wire: w6, height: 1.7, turns: 1.0, crossing_deg: 40.0,
    direction: cw}
- tension_up: {name: take_up_slack, wires: all, tension: 10.0}
- move:
    name: lift
    to:
      position: [0.0, 0.0, 0.7]
    duration: 6.0
- move:
    name: toward_pillars
    to:
      position: [-0.3, 0.1, 0.8]
      rpy_deg: [0.0, 0.0, 10.0]
    duration: 5.0
- move:
    name: back
    to:
      position: [0.1, 0.0, 0.7]
    duration: 5.0
- hold: {name: hold, duration: 2.0}
wires:
- {winch: 0, anchor: floor_a}
- {winch: 1, anchor: floor_d}
- {winch: 2, anchor: floor_c}
- {winch: 3, anchor: floor_b}
- {winch: 4, anchor: hook_d}
- {name: w5, winch: 5, anchor: pillar_w}
- {name: w6, winch: 6, anchor: pillar_s}
- {winch: 7, anchor: hook_a}
drones:
- name: d_w5
  link: {type: sim}
  start:
    position: [-0.421, 0.27, 0.0]
    yaw_deg: 147.3
  carries: w5
- name: d_w6
  link: {type: sim}
  start:
    position: [-0.421, -0.27, 0.0]
    yaw_deg: -147.3
  carries: w6
