# cdprl — CI profile: tiny but complete; what .ci/run executes end to end
#   snakemake --cores 2 --configfile config/ci.yaml
# Complete on its own (validated against workflow/schemas/config.schema.yaml); comments: see config.yaml.
# Tiny: 2 linear + 2 circular training trajectories, 2 repeats, 2 paths, 2 seeds, 2 x 20 IQL steps.
# Same robots, timing and trajectory shapes as the paper scale (episodes stay 300 x 10 ms).

outdir: results/ci

robot: ipanema2_caspr
lab_robot: ipanema2_lab

seeds: [0, 1]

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
      - [ 0.306,   0.739,  -0.6]
    val_ends:
      - [ 0.779,   0.45,    0.436]
  circular:
    centre: [0.0, 0.0, 0.0]
    train_radii: [1.0]
    directions: [ccw, cw]
    val_radii: [0.5]
    val_directions: [ccw]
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
    repeats: 2
    steps: 300
    dt_dynamics: 0.01
    dt_action: 0.01
    m_range: [0.0, 1.2e-4]
    eta: 0.03
    shards: 1
  circular:
    repeats: 2
    steps: 300
    dt_dynamics: 0.002
    dt_action: 0.01
    m_range: [0.0, 2.0e-5]
    eta: 0.03
    shards: 1
  experiment:
    repeats: 2
    dt_plc: 0.002
    dt_action: 0.04
    segments: 20
    m_range: [-0.02, 0.02]
    eta_frac: 0.1
    shards: 1

iql:
  epochs: 2
  steps_per_epoch: 20
  batch_size: 64
  hidden: [256, 256]
  torch_threads: 1
  policies:
    linear: [linear]
    circular: [circular]
    combined: [linear, circular]
  sim:                          # §3.5 (preset "sim"); IQLConfig field names
    policy_lr: 1.0e-5
    value_lr: 2.0e-5            # Q and V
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
    policy_lr: 3.0e-5
    value_lr: 1.0e-5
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

generalisation:                 # tiny: one lab line and one simulation line, both outside the training hull
  payload_rel: [0.0, 0.4]
  lab_lines:
    - {end: [-0.4, 0.5, 0.3], duration_s: 3.0, hold_s: 1.0}
  sim_lines:
    - {end: [0.6, -0.4, 0.3], duration_s: 3.0}
  sim_arcs: []                  # (lists not given here would be merged in from config/config.yaml)

figures:
  dpi: 80
