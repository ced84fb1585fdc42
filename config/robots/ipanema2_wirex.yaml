# IPAnema 2 as measured at Fraunhofer IPA (WireX file), for sensitivity studies against the symmetrised
# CASPR model (ipanema2_caspr.yaml). SI units throughout: m, kg, N, s, rad.
#
# Geometry: gldkhoward/WireX @8a0db46 (MIT), wirex-master/config/robots/IPAnema2.wcrfx (Fraunhofer IPA;
#   measured values): base anchors a_i (base frame) and platform anchors b_i (platform frame, origin =
#   pose position q[0:3]). Same cable numbering and topology as CASPR "original" (upper corners -> lower
#   platform points, lower corners -> upper platform points). CASPR "original" is this geometry
#   symmetrised: platform shifted +0.098 m in x and +0.3 m in z, frame rounded to +-4, +-3, z = 1 / 5.
# Everything else (mass, inertia, limits, cable, winch) is copied from ipanema2_caspr.yaml, so the two
#   files differ only in geometry, COM, home and workspace.
# Cite: Pott et al., "IPAnema: A family of Cable-Driven Parallel Robots for Industrial Applications",
#   Cable-Driven Parallel Robots, MMS 12, Springer, pp. 119-134.
name: ipanema2_wirex
description: WireX-measured IPAnema 2 geometry (Fraunhofer IPA), otherwise as ipanema2_caspr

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

# Platform. CASPR has 10 kg and I = 1 kg m^2; the paper's robot is a "high payload" CDPR, so we use the load
# of WireX's measured IPAnema 2 file (load_mass 25 kg) and scale CASPR's inertia by the same 2.5x.
mass: 25.0                               # kg, platform + payload as the controllers know it (nominal)
# COM: the geometric centre of the attachment points (x: (-0.748+0.552)/2 = (-0.848+0.652)/2 = -0.098,
# y 0, z: (-0.05+0.45)/2 = 0.2), i.e. the same place on the platform as CASPR's com_location (0, 0, 0.5).
# WireX's own "centre of gravity" (0, 1.0, 0.2) lies 0.9 m outside the 0.25 m deep platform, which we
# take for a placeholder rather than a measurement.
com: [-0.098, 0.0, 0.2]                  # m, centre of mass in the platform frame
inertia: [[2.5, 0, 0], [0, 2.5, 0], [0, 0, 2.5]]   # kg m^2 about the COM, platform axes
gravity: 9.81                            # m/s^2 (CASPR SystemModel.GRAVITY_CONSTANT), acting along -z

# Tension limits (as ipanema2_caspr.yaml): WireX's IPAnema 2 file gives min_cable_load 40 N,
# max_cable_load 1000 N.
f_min: 40.0                              # N
f_max: 1000.0                            # N

# Home: the COM at the frame's vertical centre, as in ipanema2_caspr (COM z 3.0 in its 1-5 m frame).
# Mean anchor heights here are 0.531 m (lower) and 4.666 m (upper) -> centre 2.598 m; minus the 0.2 m COM
# offset -> z = 2.4. The closed form with 25 kg, COM above and 40-1000 N is feasible there with wide
# margins (cdprl.tension.closed_form: forces 407-631 N at z 2.5, 453-590 N at z 2.25; checked in
# tests/test_robot.py). The workspace is ipanema2_caspr's box moved by the same -0.1 m in z (frame centre
# 0.4 m lower, COM offset 0.3 m smaller); at zero orientation the CF stays feasible up to z = 4.0 m.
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

# The plant's deviations from the nominal model above (docs/design.md §3.5, "reality gap"). Each switchable alone.
reality: {}
