# IPAnema 2 (CASPR model), the simulation robot of the paper (§3.5). SI units throughout: m, kg, N, s, rad.
#
# Geometry: CASPR darwinlau/CASPR @a6971ee, data/model_config/models/SCDM/spatial_manipulators/IPAnema_2/
#   IPAnema_2_cables.xml, cable set "original" (attachment_reference="joint": b_i in the platform frame whose
#   origin is the pose position q[0:3]). Body: IPAnema_2_bodies.xml (SPATIAL_EULER_XYZ, com_location 0 0 0.5).
# Cite: Pott et al., "IPAnema: A family of Cable-Driven Parallel Robots for Industrial Applications",
#   Cable-Driven Parallel Robots, MMS 12, Springer, pp. 119-134.
name: ipanema2_caspr
description: CASPR IPAnema 2 geometry with a high-payload platform (paper's simulation robot)

base_anchors:          # a_i, base frame [m]  (CASPR "original")
  - [-4.0,  3.0, 5.0]
  - [ 4.0,  3.0, 5.0]
  - [ 4.0, -3.0, 5.0]
  - [-4.0, -3.0, 5.0]
  - [-4.0,  3.0, 1.0]
  - [ 4.0,  3.0, 1.0]
  - [ 4.0, -3.0, 1.0]
  - [-4.0, -3.0, 1.0]
platform_anchors:      # b_i, platform frame [m]  (CASPR "original")
  - [-0.65,  0.125, 0.25]
  - [ 0.65,  0.125, 0.25]
  - [ 0.65, -0.125, 0.25]
  - [-0.65, -0.125, 0.25]
  - [-0.75,  0.10,  0.75]
  - [ 0.75,  0.10,  0.75]
  - [ 0.75, -0.10,  0.75]
  - [-0.75, -0.10,  0.75]

# Platform. CASPR has 10 kg and I = 1 kg m^2; the paper's robot is a "high payload" CDPR, so we use the load
# of WireX's measured IPAnema 2 file (load_mass 25 kg) and scale CASPR's inertia by the same 2.5x.
mass: 25.0                               # kg, platform + payload as the controllers know it (nominal)
com: [0.0, 0.0, 0.5]                     # m, centre of mass in the platform frame (CASPR com_location)
inertia: [[2.5, 0, 0], [0, 2.5, 0], [0, 0, 2.5]]   # kg m^2 about the COM, platform axes
gravity: 9.81                            # m/s^2 (CASPR SystemModel.GRAVITY_CONSTANT), acting along -z

# Tension limits. CASPR's 0-200 N cannot hold 25 kg over the workspace; WireX's IPAnema 2 file gives
# min_cable_load 40 N, max_cable_load 1000 N. The closed form is checked feasible on every configured
# trajectory by the `robot` rule (results/robot/feasibility.json).
f_min: 40.0                              # N
f_max: 1000.0                            # N

home: [0.0, 0.0, 2.5, 0.0, 0.0, 0.0]     # pose [m, rad] that trajectories are relative to (mid-height)
workspace:                               # pose box used by guards, cold-start FK and feasibility maps
  lower: [-3.0, -2.2, 0.6, -0.5, -0.5, -0.5]
  upper: [ 3.0,  2.2, 4.2,  0.5,  0.5,  0.5]

cable:
  # Dyneema SK78 braided rope, 6 mm (WireX: cable radius 0.006 m? -> we take 6 mm diameter, IPAnema's
  # usual rope). Effective axial stiffness of a braided 6 mm Dyneema rope: E_eff ~ 25 GPa on the
  # 28.3 mm^2 cross-section -> EA ~ 7e5 N (braided ropes are far softer than the fibre's ~110 GPa).
  stiffness: 7.0e+5                      # EA [N], nominal (what the controllers assume)
  damping_ratio: 5.0e-4                  # DA = damping_ratio * EA  [N s]  (~5 % modal damping, docs/design.md §5)
  linear_density: 0.023                  # kg/m (WireX "weight 0.023"), used by the flexible (ANCF) mode
  bending_stiffness: 0.05                # EI [N m^2], braided rope (flexible mode only)

winch:
  drum_radius: 0.05                      # m
  reflected_mass: 20.0                   # kg, drum + motor inertia seen at the cable (J / r^2)
  encoder_counts_per_rev: 131072         # 2^17 counts per drum revolution
  servo:                                 # cascaded position loop of the drive, run every control cycle
    position_gain: 80.0                  # 1/s   (following error = v / position_gain, typical of CNC axes)
    velocity_gain: 8000.0                # N s/m  (stiff velocity loop on the reflected mass)
    integral_time: 0.05                  # s, integral action of the velocity loop (removes static load error)
  control_period: 0.002                  # s, PLC cycle (paper §3.1)

# The plant's deviations from the nominal model above (docs/design.md §3.5, "reality gap"). Each switchable alone.
reality:
  seed: 7                                # draws the anchor calibration errors and sensor biases (fixed per robot)
  stiffness:                             # rope modulus known to ~15 %: braided Dyneema creeps and stiffens
    scale: 0.8                           #   with load history; true EA = 0.8 x nominal
  drum_radius:                           # drum radius / rope-layer diameter tolerance of +-0.25 mm on a
    rel: [0.004, -0.003, 0.005, -0.002, 0.003, -0.004, 0.002, -0.005]   # +-0.25 mm on a 50 mm drum: +-0.5 %
  anchors:                               # frame anchors surveyed to ~5 mm (1 sigma), platform anchors to 1 mm
    base_sigma: 0.005
    platform_sigma: 0.001
  pulley:                                # swivelling exit pulleys at the base anchors; the nominal model
    radius: 0.04                         #   uses fixed points a_i (radius of IPAnema-type pulleys, ~40 mm)
  payload:                               # a tool/payload 10 % heavier than modelled, COM 2 cm lower
    rel: 0.10
    com_offset: [0.0, 0.0, -0.02]
  servo_lag: {}                          # the drives' position loop runs without velocity feed-forward:
                                         #   following error v / K_v (K_v = winch.servo.position_gain)
  sensor_noise:                          # tension sensors: 2 N noise + 1 % gain error; mocap 0.2 mm
    tension_sigma: 2.0
    tension_bias_rel: 0.01
    mocap_sigma: 0.0002
