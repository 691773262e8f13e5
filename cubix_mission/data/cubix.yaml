# CubiX robot description (shipped default).
#
# Numbers marked [paper] come from Inoue et al., "CubiX: Portable Wire-Driven
# Parallel Robot Connecting to and Utilizing the Environment" (Sec. II, Table I).
# Everything else is an ASSUMPTION the paper does not state; the reasoning is in
# docs/robot.md. All values are SI unless the key says otherwise.
name: cubix

body:
  # Cube edge. Assumption: a NUC 12 Pro (117 x 112 mm), three batteries and
  # eight 16 mm x 35 mm winches fit in a 0.26 m cube.
  size: 0.26
  # Assumption: PC 0.6 kg, batteries 1.4 kg, 8 wire modules 0.8 kg, plates and
  # camera 1.7 kg.
  mass: 4.5
  # Assumption: batteries in the middle tier, PC below -> CoM 10 mm below centre.
  com_in_body: [0.0, 0.0, -0.01]
  # Uniform solid cube m s^2 / 6 about the CoM, body axes.
  inertia_about_com: [[0.0507, 0.0, 0.0], [0.0, 0.0507, 0.0], [0.0, 0.0, 0.0507]]

# Wire exit points (relay units) in the body frame. The relay units sit on the
# cube's four vertical edges (Sec. II-A: modules along the edges, wires leaving
# through relay points on the opposite edges), two per edge at z = +-0.08 m.
# Winch i leaves through exit_points_in_body[i].
exit_points_in_body:
  - [0.13, 0.13, 0.08]
  - [-0.13, 0.13, 0.08]
  - [-0.13, -0.13, 0.08]
  - [0.13, -0.13, 0.08]
  - [0.13, 0.13, -0.08]
  - [-0.13, 0.13, -0.08]
  - [-0.13, -0.13, -0.08]
  - [0.13, -0.13, -0.08]

winch:
  max_continuous_tension: 180.0   # [paper] N
  winding_speed: 0.242            # [paper] m/s at full current, unloaded
  wire_capacity: 5.3              # [paper] m of wire on the drum
  torque_constant: 0.014          # [paper] N m / A (14 mNm/A)
  gear_ratio: 53.0                # [paper] planetary 53:1
  drum_radius: 0.008              # [paper] pulley diameter 16 mm
  efficiency_pulley: 0.95         # assumption: mu_p, drum + relay pulleys
  efficiency_gear: 0.75           # assumption: mu_G, 3-stage planetary
  rotor_inertia: 9.0e-8           # assumption: kg m^2, 16 mm DC motor rotor
  drum_inertia: 2.0e-6            # assumption: kg m^2, drum on the output shaft
  friction_coulomb: 1.5           # assumption: N at the wire (shaft friction)
  friction_viscous: 4.0           # assumption: N s/m at the wire
  current_limit: 3.0              # assumption: A, driver peak (180 N needs ~2.7 A)
  # Motor electrics: the winding-speed limit arises from back-EMF against the
  # supply. K_e = K_t. supply_voltage is chosen so that unloaded winding at full
  # current settles at the paper's 242 mm/s (see docs/robot.md).
  winding_resistance: 1.6         # assumption: Ohm
  supply_voltage: 22.51           # assumption: V effective at the motor
  # The wire winds in layers on the 16 mm x 35 mm pulley [paper, Sec. II-B]: with
  # w m still wound the radius is sqrt(r^2 + c w), c = d^2 / (pi b) for the 1 mm
  # wire on the 35 mm wide drum, turn on turn: 8 mm bare, 10.6 mm full. Each amp
  # pulls r/8mm less at the wire and a motor turn pays out more (docs/robot.md).
  drum_radius_growth: 9.0946e-6   # m^2 per m of wound wire
  # Paying out under load the load drives the gear: tooth friction reverses with the
  # power flow, so an amp holds 1/(mu_p mu_G mu_b) (~2x) the driving pull. Assumption:
  # back-driven as efficiently as driven (docs/robot.md, "Back-drive").
  efficiency_backdrive: 0.7125    # mu_b [-]; 0: the same gain both ways

wire:
  material: vectran               # [paper]
  diameter: 0.001                 # [paper] m
  breaking_strength: 1000.0       # [paper] N
  axial_stiffness: 30000.0        # assumption: EA [N]; braided 1 mm Vectran
  axial_damping: 150.0            # assumption: N s per unit strain rate

tension:
  f_min: 5.0                      # N, keeps every wire taut
  f_max: 180.0                    # N, the paper's continuous rating

# Tracking camera (RealSense T265) on the top face, looking along +x.
camera:
  position_in_body: [0.0, 0.0, 0.14]
  rpy_deg: [0.0, 0.0, 0.0]
