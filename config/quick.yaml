# cdprl — quick profile: the same stages and figures as config/config.yaml at small scale (minutes).
#   snakemake --cores 2 --configfile config/quick.yaml      (or: make quick)
# Complete on its own (validated against workflow/schemas/config.schema.yaml); comments: see config.yaml.
# Smaller: 8 of the 16 linear / 6 of the 10 circular training trajectories, fewer repeats, 3 seeds,
# 20 x 100 IQL steps, one beta convention. Same robot, timing and trajectory shapes.

outdir: results/quick

robot: ipanema2_caspr
lab_robot: ipanema2_lab

seeds: [0, 1, 2]

mdp:
  action_bound_m: 3.0e-4
  reward_action_weight: 10.0
  action_delay_cycles: 1

plant:
  mode: elastic
  ancf_elements: 4
  reality: true

feasibility:
  require: closed_form

trajectories:
  linear:
    start: [0.0, 0.0, 0.0]
    duration_s: 3.0
    train_ends:
      - [ 1.0,     0.0,     0.0]
      - [ 0.0,     1.0,     0.0]
      - [-1.0,     0.0,     0.0]
      - [ 0.0,    -1.0,     0.0]
      - [ 0.739,   0.306,   0.6]
      - [-0.306,   0.739,   0.6]
      - [-0.739,  -0.306,   0.6]
      - [ 0.306,  -0.739,   0.6]
    val_ends:
      - [ 0.779,   0.45,    0.436]
      - [-0.779,  -0.45,    0.436]
  circular:
    centre: [0.0, 0.0, 0.0]
    train_radii: [1.0, 0.6, 0.2]
    directions: [ccw, cw]
    val_radii: [0.5]
    val_directions: [ccw, cw]
    start_angle_rad: 0.0
    sweep_rad: 3.141592653589793
    duration_s: 3.0
  experiment:
    start: [0.0, 0.0, 0.0]
    dwell_s: 1.0
    paths:
      - name: exp_path_1
        parts:
          - {to: [0.5, 0.0, 1.0], duration_s: 4.0}
          - {to: [0.5, 1.0, 1.0], duration_s: 3.0}
        homing_s: 5.0
      - name: exp_path_2
        parts:
          - {to: [0.0, 1.0, 0.5], duration_s: 4.0}
          - {to: [0.6, 0.8, 1.2], duration_s: 3.0}
        homing_s: 5.0
      - name: exp_path_3
        parts:
          - {to: [0.8, 0.5, 0.5], duration_s: 4.0}
          - {to: [0.2, 1.2, 0.8], duration_s: 3.0}
        homing_s: 5.0
      - name: exp_path_4
        parts:
          - {to: [0.3, 0.6, 1.2], duration_s: 5.0}
          - {to: [0.7, 1.1, 0.3], duration_s: 4.0}
        homing_s: 5.0
      - name: exp_path_5
        parts:
          - {to: [0.6, 0.4, 0.0], duration_s: 3.0}
          - {to: [0.4, 1.2, 1.0], duration_s: 4.0}
        homing_s: 6.0
    test_line:
      start: [0.0, 0.0, 0.0]
      end: [0.5, 1.0, 1.0]
      duration_s: 5.0
      hold_s: 1.0

collect:
  seed: 1000
  distribution: truncnorm
  truncnorm_sigma_frac: 0.5
  linear:
    repeats: 6
    steps: 300
    dt_dynamics: 0.01
    dt_action: 0.01
    m_range: [0.0, 1.2e-4]
    eta: 0.03
    shards: 2
  circular:
    repeats: 8
    steps: 300
    dt_dynamics: 0.002
    dt_action: 0.01
    m_range: [0.0, 2.0e-5]
    eta: 0.03
    shards: 2
  experiment:
    repeats: 6
    dt_plc: 0.002
    dt_action: 0.04
    segments: 20
    m_range: [-0.02, 0.02]
    eta_frac: 0.1
    shards: 2

iql:
  epochs: 10
  steps_per_epoch: 500
  batch_size: 512
  hidden: [256, 256]
  torch_threads: 1
  policies:
    linear: [linear]
    circular: [circular]
    combined: [linear, circular]
  sim:                          # §3.5 (preset "sim"); IQLConfig field names
    # QUICK-SCALE DEVIATION: the paper's lrs (policy 1e-5, value 2e-5) barely move the networks in the
    # 5k steps of this profile (measured: policies worse than open loop); 3e-4 (the IQL paper's / JAX
    # default) makes the small run informative. config/config.yaml keeps the paper's values.
    policy_lr: 3.0e-4
    value_lr: 3.0e-4            # Q and V
    policy_update_period: 3     # "policy weights update delayed by three cycles"
    discount: 0.99
    beta: 5.0
    beta_convention: inverse_temperature   # exp(beta A) (IQL paper); ablation beta_temperature: exp(A / beta)
    expectile: 0.85
    exp_adv_clip: 100.0
    # DEVIATION (README "Does the learned compensation beat open loop?"): the policy does not see the
    # "action to be performed" (state part 5, columns 27-29); the critics see the whole 30-value state.
    # With it, the policy copies its previous action and the integrated compensation drifts.
    # Ablation paper_actor_state restores the paper's policy input.
    actor_exclude_obs: [27, 28, 29]
  experiment:                   # Table 1 (preset "experiment"); rewards 0.04 r + 2.8 applied by the data stage
    # QUICK-SCALE DEVIATION (as for sim): 3e-4 instead of the paper's 3e-5 / 1e-5 for the 5k steps here.
    policy_lr: 3.0e-4
    value_lr: 3.0e-4
    policy_update_period: 1
    discount: 0.99
    beta: 5.0
    beta_convention: inverse_temperature
    expectile: 0.85
    exp_adv_clip: 100.0
    # DEVIATION (README "Does the learned compensation beat open loop?"): the policy does not see the
    # "action to be performed" (state part 5, columns 27-29); the critics see the whole 30-value state.
    # With it, the policy copies its previous action and the integrated compensation drifts.
    # Ablation paper_actor_state restores the paper's policy input.
    actor_exclude_obs: [27, 28, 29]

evaluate:
  controllers: [open_loop, open_loop_tension, behaviour_max, drl]  # behaviour_max: eq. 14 at m_max (ceiling)
  sets: [val]
  episodes: 1
  fk_max_iter: 100
  fk_tol: 1.0e-12

lab:
  source: emulated
  replay_dir: null
  match:
    threshold_mm: 0.15
    search_before_ms: 700
    search_after_ms: 300
    window_s: 1.0
    max_cost_mm: 2.0            # reject a match whose mean distance after the offset exceeds this
  rest_s: 1.0                   # robot at rest before and after each motion (the logs cover it)
  scope_sample_ms: 10           # TwinCAT Scope sample time (a multiple of the 2 ms task)
  timing_adjustment: true       # §3.2-3.3 one-cycle action delay + policy-loop timeline matching
  emulated:
    vicon_rate_hz: 100
    vicon_noise_mm: 0.2
    ads_latency_ms: [13, 17]
    policy_ms: 0.5              # network forward pass on the host (modelled)
    start_offset_s: [-0.5, 0.2] # Vicon log time minus Scope log time, drawn per episode (> 0: Vicon started first)
    clock_drift_ppm: 20.0
  live:
    ams_net_id: ""
    host: ""
    port: 851
    deadline_ms: 40

generalisation:                 # held-out trajectories and payloads: every controller, no retraining
  # true payload relative to the nominal mass; replaces the evaluated robot's reality.payload.rel in the
  # plant only (the controllers keep the nominal model). The robot files' own gaps are +0.10 (simulation)
  # and +0.04 (lab); every entry below is closed-form feasible at each of these masses (checked).
  payload_rel: [-0.2, 0.0, 0.2, 0.4]
  # lab robot, through the PLC link, scored from the matched Vicon log like the test line. Outside the
  # convex hull of the experiment paths' reference positions (measured: `cdprl generalise check`, column
  # in_hull of the table): gen_lab_5-8 (negative x or y, below home, beyond x = 0.8 m); gen_lab_1-4 inside.
  lab_lines:
    - {end: [0.6, 0.6, 0.6], duration_s: 4.0, hold_s: 1.0}
    - {end: [0.3, 1.0, 0.4], duration_s: 4.0, hold_s: 1.0}
    - {end: [0.5, 0.3, 0.9], duration_s: 4.0, hold_s: 1.0}
    - {start: [0.4, 0.2, 0.2], end: [0.2, 0.9, 0.6], duration_s: 4.0, hold_s: 1.0}
    - {end: [-0.5, 0.5, 0.3], duration_s: 4.0, hold_s: 1.0}
    - {end: [0.5, -0.6, 0.2], duration_s: 4.0, hold_s: 1.0}
    - {end: [-0.4, -0.4, -0.3], duration_s: 4.0, hold_s: 1.0}
    - {end: [1.0, 0.8, 0.6], duration_s: 5.0, hold_s: 1.0}
  # simulation robot, scored like the validation trajectories (episode = the trajectory). Outside the hull
  # of the linear and circular training references: gen_line_4 (0.9 m below home), gen_line_5 (1.24 m out),
  # gen_arc_2 (r = 1.2 m), gen_arc_3 (0.9 m above home); the others inside.
  sim_lines:
    - {end: [0.5, 0.5, 0.3], duration_s: 3.0}
    - {end: [-0.6, 0.3, 0.2], duration_s: 3.0}
    - {end: [0.6, -0.4, 0.3], duration_s: 3.0}
    - {end: [0.3, 0.2, -0.9], duration_s: 3.0}
    - {end: [1.2, 0.3, 0.2], duration_s: 3.0}
  sim_arcs:                     # horizontal, start at centre + (r, 0, 0), quintic angle profile
    - {radius: 0.4, direction: ccw, sweep_rad: 3.141592653589793, duration_s: 3.0}
    - {radius: 1.2, direction: ccw, sweep_rad: 1.5707963267948966, duration_s: 3.0}
    - {centre: [0.0, 0.0, 0.9], radius: 0.4, direction: cw, sweep_rad: 3.141592653589793, duration_s: 3.0}

figures:
  dpi: 150
