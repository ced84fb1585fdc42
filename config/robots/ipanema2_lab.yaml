# IPAnema 2-type "high payload" LAB robot of the emulated experiment stage (paper §4: the real robot, tested
# on the line home -> home + (0.5, 1, 1) m, 5 s quintic move then 1 s hold). SI units: m, kg, N, s, rad.
#
# A copy of ipanema2_wirex.yaml (geometry, COM, home, workspace, f_min/f_max, cable and winch unchanged, same
# sources) with two changes: a heavier platform + payload (35 kg, below) and its own reality gap (`reality`).
# Geometry: gldkhoward/WireX @8a0db46 (MIT), wirex-master/config/robots/IPAnema2.wcrfx (Fraunhofer IPA;
#   measured values): base anchors a_i (base frame) and platform anchors b_i (platform frame, origin =
#   pose position q[0:3]). Same cable numbering and topology as CASPR "original" (upper corners -> lower
#   platform points, lower corners -> upper platform points).
# Cite: Pott et al., "IPAnema: A family of Cable-Driven Parallel Robots for Industrial Applications",
#   Cable-Driven Parallel Robots, MMS 12, Springer, pp. 119-134.
#
# End-point error on the test line with this gap (true position - reference at t = 6 s, end of the hold;
# ExudynStepper, 2 ms PLC cycle, no compensation):
#   open_loop          e = (-4.0, -12.5, -8.1) mm, |e| = 15.4 mm   (paper: 16.26 mm)
#   open_loop_tension  e = (-4.2, -11.5, -6.0) mm, |e| = 13.6 mm   (paper: 12.33 mm)
# Per axis <= 1.25 % of the axis displacement (0.5, 1, 1) m, i.e. inside what the experiment behaviour
# policy's m dx, |m| <= 0.02 (eq. 15), can represent. Nominal plant (no gap): 2.4 mm / 0.0 mm.
# Measured by:  .venv/bin/python tests/test_lab_robot.py   (prints these numbers and the per-gap table)
name: ipanema2_lab
description: IPAnema 2 lab robot (WireX geometry, 35 kg high payload, lab reality gap), experiment stage (§4)

base_anchors:          # a_i, base frame [m]  (WireX IPAnema2.wcrfx)
  - [-4.404953,  2.811320, 4.625939]
  - [ 4.336849,  2.810792, 4.617080]
  - [ 3.923764, -2.917224, 4.701115]
  - [-3.993982, -2.914584, 4.718823]
  - [-4.417599,  2.791326, 0.537441]
  - [ 4.311852,  2.813099, 0.509426]
  - [ 3.902900, -2.918080, 0.518803]
  - [-4.001850, -2.916926, 0.557049]
platform_anchors:      # b_i, platform frame [m]  (WireX IPAnema2.wcrfx)
  - [-0.748,  0.125, -0.050]
  - [ 0.552,  0.125, -0.050]
  - [ 0.552, -0.125, -0.050]
  - [-0.748, -0.125, -0.050]
  - [-0.848,  0.100,  0.450]
  - [ 0.652,  0.100,  0.450]
  - [ 0.652, -0.100,  0.450]
  - [-0.848, -0.100,  0.450]

# Platform + payload. The paper's lab robot is a "high payload" CDPR: we load it with 35 kg (1.4 x the 25 kg
# of the simulation robot, e.g. a ~10 kg tool on the WireX 25 kg load) and scale the inertia with the mass
# (2.5 -> 3.5 kg m^2, same radius of gyration). 35 kg is about the heaviest load for which the closed form
# with the file's 40-1000 N keeps a margin on every experiment path: the binding point is the top of
# exp_path_2 (home + (0.6, 0.8, 1.2) m), where the lower cable 8 loses ~2.8 N per extra kg. At 35 kg
# (dynamic wrench, 2 ms samples) the minima are 67.2 N on the test line and 45.6 N on the experiment paths
# (exp_path_2; the others >= 54.5 N), maxima <= 836 N; 40 kg would leave exp_path_2 infeasible (31.7 N).
mass: 35.0                               # kg, platform + payload as the controllers know it (nominal)
# COM: the geometric centre of the attachment points, as in ipanema2_wirex (see there).
com: [-0.098, 0.0, 0.2]                  # m, centre of mass in the platform frame
inertia: [[3.5, 0, 0], [0, 3.5, 0], [0, 0, 3.5]]   # kg m^2 about the COM, platform axes (2.5 x 35 / 25)
gravity: 9.81                            # m/s^2 (CASPR SystemModel.GRAVITY_CONSTANT), acting along -z

# Tension limits (as ipanema2_caspr.yaml): WireX's IPAnema 2 file gives min_cable_load 40 N,
# max_cable_load 1000 N.
f_min: 40.0                              # N
f_max: 1000.0                            # N

# Home: the COM at the frame's vertical centre, as in ipanema2_caspr (COM z 3.0 in its 1-5 m frame).
# Mean anchor heights here are 0.531 m (lower) and 4.666 m (upper) -> centre 2.598 m; minus the 0.2 m COM
# offset -> z = 2.4 (ipanema2_wirex's home and workspace, unchanged). With 35 kg the closed form gives
# 401-643 N at home and, at zero orientation above home, stays feasible up to z = 3.9 m (wirex: 4.0 m), so
# the top of the workspace box (z > ~3.95 m) is closed-form infeasible for this load (no trajectory
# goes there).
home: [0.0, 0.0, 2.4, 0.0, 0.0, 0.0]     # pose [m, rad] that trajectories are relative to (mid-height)
workspace:                               # pose box used by guards, cold-start FK and feasibility maps
  lower: [-3.0, -2.2, 0.5, -0.5, -0.5, -0.5]
  upper: [ 3.0,  2.2, 4.1,  0.5,  0.5,  0.5]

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

# The lab plant's deviations from the nominal model above (docs/design.md §3.5, "reality gap"), each switchable
# alone. Distinct from ipanema2_caspr's simulation gap: a real, heavily loaded robot whose end error is
# dominated by STATIC, position-dependent errors (elasticity under load, drum / rope-layer scale, anchor
# calibration, pulleys), not by servo lag. Test-line end error [mm], open loop, with ONE gap on (the nominal
# plant alone gives (0.25, -1.00, -2.12), 2.4, from the nominal cable elasticity; included in each row):
#   stiffness (0.5, -2.0, -4.2) 4.7 | drum_radius (-4.7, -9.3, -10.8) 15.1 | anchors (1.6, -0.9, -3.7) 4.1
#   pulley (-0.6, -3.4, 4.5) 5.7 | payload (0.25, -1.0, -2.2) 2.4 | servo_lag, sensor_noise: no effect;
# all gaps on but ONE: without drum_radius 4.4, pulley 18.1, stiffness 13.6, anchors 15.1, payload 15.3.
# The error grows with the displacement (about 1.25 % of dy and 0.8 % of dx, dz at every experiment-path
# part end) and is back to 0.12 mm at home.
reality:
  seed: 19                   # draws the anchor calibration errors and sensor biases (fixed per robot; one of
                             #   a few seeds tried, picked for a realisation in the paper's error range)
  stiffness:                 # effective EA = 0.5 x the nominal 7e5 N (E_eff ~ 12 GPa): at 40-850 N (< 3 % of
    scale: 0.5               #   the 6 mm rope's ~30 kN break load) braided Dyneema is in its soft,
                             #   constructional-stretch range; winch, pulley mount and frame add compliance
  drum_radius:               # rope-layer radius: the braided rope flattens in the drum groove under load
    rel: [-0.0075, -0.0106, -0.0063, -0.0076, -0.0088, -0.0061, -0.0090, -0.0081]
                             #   (~0.8 mm of its 6 mm), so the effective winding radius is ~0.4 mm below the
                             #   nominal 50 mm (-0.8 %), +-0.15 mm per winch (groove machining, rope-diameter
                             #   variation): mean -0.80 %, spread +-0.3 %
  anchors:                   # the WireX values are a survey of the robot at IPA; the lab robot's pulley
    base_sigma: 0.008        #   swivel points are known to ~8 mm (1 sigma: frame re-assembled, anchor =
    platform_sigma: 0.0015   #   pulley axis), the platform points to 1.5 mm
  pulley:                    # swivelling exit pulleys at the base anchors, ignored by the nominal model:
    radius: 0.035            #   D = 70 mm, D/d ~ 12 for the 6 mm fibre rope
  payload:                   # tool, cabling and mocap markers: the true load is 4 % (1.4 kg) heavier than
    rel: 0.04                #   weighed, its COM 4 cm lower (the tool hangs below the platform) and 1 cm
    com_offset: [0.01, 0.0, -0.04]   # off-centre in x
  servo_lag:                 # off: the lab's drives (TwinCAT NC axes) run their position loop with velocity
    enabled: false           #   feed-forward, so no following error v / K_v remains
  sensor_noise:              # winch load cells: 3 N noise + 2 % gain error (field-calibrated); motion capture
    tension_sigma: 3.0       #   (Vicon) 0.1 mm per axis (paper: "< 0.2 mm error"; cdprl.hardware.mocap's
    tension_bias_rel: 0.02   #   default)
    mocap_sigma: 0.0001
