# cdprl — paper-scale configuration (the default; `snakemake --cores 2`).
# Validated against workflow/schemas/config.schema.yaml before any rule runs (cdprl.config.load_config).
# SI units (m, s, rad, N, kg) unless a key says otherwise (…_mm, …_ms, …_hz).
# Paper: Chen, Kim, Ko, Kim, "Compensated Motion and Position Estimation of a Cable-driven Parallel Robot
# Based on Deep Reinforcement Learning" — section numbers below refer to it.

outdir: results                 # every output goes under here; ablations use results/ablations/NAME
adopt_trainings: null           # a folder laid out as outdir (e.g. docs/results/paper/outputs, the record):
                                # its trainings are copied, not retrained, where each is this very training
                                # (same config, dataset, training code and torch; cdprl.adopt)

robot: ipanema2_caspr           # simulation robot: config/robots/NAME.yaml (CASPR IPAnema 2, §3.5)
lab_robot: ipanema2_lab         # experiment robot (WireX-measured IPAnema 2, 35 kg, its own reality gap) for §4

seeds: [0, 1, 2, 3, 4]          # training/evaluation seeds (one policy per seed)

mdp:                            # §3.4
  action_bound_m: 3.0e-4        # |act| < 0.3 mm per axis, mapped to [-1, 1]
  reward_action_weight: 10.0    # c in r = -||p - p_ref|| - c act^T act (eq. 10)
  action_delay_cycles: 1        # action executed one action cycle after it is computed (§3.1)

plant:
  mode: elastic                 # elastic (axially elastic straight cables) | flexible (ANCF cable elements)
  ancf_elements: 4              # ANCF elements per cable in flexible mode
  reality: true                 # true = the robot file's reality-gap section is on; false = nominal plant

feasibility:
  require: closed_form          # rule `robot` fails unless every trajectory is feasible with this method
                                # (closed_form | improved_closed_form | none)

trajectories:                   # every point is RELATIVE to the robot's home pose (config/robots/*.yaml)
  linear:                       # §3.5, Fig. 7: 16 training lines from one start point
    start: [0.0, 0.0, 0.0]
    duration_s: 3.0             # = collect.linear.steps * dt_action = 300 * 10 ms (one episode)
    # 8 ends on a horizontal ring (1 m, every 45 deg) + 8 between them (0.8 m out, +-0.6 m in z): every
    # move is 1.0 m long, peak speed 1.875 * 1.0 / 3.0 = 0.625 m/s (docs/design.md §3.6 worked example).
    train_ends:
      - [ 1.0,     0.0,     0.0]
      - [ 0.7071,  0.7071,  0.0]
      - [ 0.0,     1.0,     0.0]
      - [-0.7071,  0.7071,  0.0]
      - [-1.0,     0.0,     0.0]
      - [-0.7071, -0.7071,  0.0]
      - [ 0.0,    -1.0,     0.0]
      - [ 0.7071, -0.7071,  0.0]
      - [ 0.739,   0.306,   0.6]
      - [ 0.306,   0.739,  -0.6]
      - [-0.306,   0.739,   0.6]
      - [-0.739,   0.306,  -0.6]
      - [-0.739,  -0.306,   0.6]
      - [-0.306,  -0.739,  -0.6]
      - [ 0.306,  -0.739,   0.6]
      - [ 0.739,  -0.306,  -0.6]
    # validation: other directions (30 + 90k deg, 0.9 m out, +-0.436 m in z), also 1.0 m long
    val_ends:
      - [ 0.779,   0.45,    0.436]
      - [-0.45,    0.779,  -0.436]
      - [-0.779,  -0.45,    0.436]
      - [ 0.45,   -0.779,  -0.436]
  circular:                     # §3.5 eq. (13): OXY plane at home height, centred at home
    centre: [0.0, 0.0, 0.0]
    train_radii: [1.0, 0.8, 0.6, 0.4, 0.2]     # 1.0 - 0.2 k, k = 0..4
    directions: [ccw, cw]                      # 5 radii x 2 directions = 10 training circles
    val_radii: [0.9, 0.5, 0.3]                 # validation: other radii
    val_directions: [ccw, cw]
    start_angle_rad: 0.0        # start point home + (r, 0, 0); the episode starts at rest there
    # Half a circle per 3 s episode: a quintic angle profile over a sweep S peaks at 1.875 S / T, so the
    # peak speed is 1.875 * pi * r / 3 = 1.96 m/s at r = 1 m (a full circle would need 3.9 m/s, beyond
    # what a 25 kg IPAnema-type robot does; peak acceleration here is 3.9 m/s^2 incl. centripetal).
    sweep_rad: 3.141592653589793
    duration_s: 3.0             # = collect.circular.steps * dt_action
  experiment:                   # §4.1: five paths, quintic parts, 1 s stops, last part homing
    # The paper lists the paths only as a drawing (Fig. 10b); these cover the test line's box
    # (0..0.5, 0..1, 0..1 m) without containing it. Durations: whole seconds (multiples of the 40 ms action
    # cycle), average speed ~0.3 m/s, peak ~0.55-0.6 m/s.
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
    test_line:                  # §4.3, Fig. 10: (0,0,0) -> (0.5, 1, 1) m, 1.5 m
      start: [0.0, 0.0, 0.0]
      end: [0.5, 1.0, 1.0]
      duration_s: 5.0           # average 0.3 m/s, peak 0.56 m/s
      hold_s: 1.0               # stay at the end point (end-point error is read after the move)

collect:                        # behaviour-policy rollouts (§3.5 eq. 14, §4.1 eq. 15)
  seed: 1000                    # dataset seed; shard k uses seed + k
  distribution: truncnorm       # "truncated distribution" [32] for m and eta: truncnorm | uniform
  truncnorm_sigma_frac: 0.5     # truncnorm: mean = range centre, sigma = frac * half-width
  linear:
    repeats: 50                 # per training trajectory: 16 x 50 = 800 episodes
    steps: 300
    dt_dynamics: 0.01           # s
    dt_action: 0.01             # s
    m_range: [0.0, 1.2e-4]      # eq. (14), per episode
    eta: 0.03                   # eq. (14), per action on [-eta, eta]
    shards: 4
  circular:
    repeats: 80                 # 10 x 80 = 800 episodes
    steps: 300
    dt_dynamics: 0.002
    dt_action: 0.01
    m_range: [0.0, 2.0e-5]
    eta: 0.03
    shards: 4
  experiment:
    repeats: 50                 # 5 paths x 50 = 250 episodes
    dt_plc: 0.002               # PLC cycle
    dt_action: 0.04             # action loop; 20 PLC cycles per action
    segments: 20                # eq. (16): an action is executed in 20 segments
    m_range: [-0.02, 0.02]      # eq. (15), per episode and axis
    eta_frac: 0.1               # eq. (15): eta on [-0.1 m dx, 0.1 m dx]
    shards: 2

iql:                            # Table 1
  epochs: 300
  steps_per_epoch: 600
  batch_size: 512
  hidden: [256, 256]
  torch_threads: 1              # fixed (not snakemake's threads) for bit-identical results
  policies:                     # policy name -> datasets it is trained on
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
    # DEVIATION (docs/deviations.md "Deviations from the paper, and why (measured)"): the policy does not
    # see the "action to be performed" (state part 5, columns 27-29); the critics see the whole 30-value
    # state.
    # With it, the policy copies its previous action and the integrated compensation drifts.
    # Ablation paper_actor_state restores the paper's policy input.
    actor_exclude_obs: [action_to_perform]
  experiment:                   # Table 1 (preset "experiment"); rewards 0.04 r + 2.8 applied by the data stage
    policy_lr: 3.0e-5
    value_lr: 1.0e-5
    policy_update_period: 1
    discount: 0.99
    beta: 5.0
    beta_convention: inverse_temperature
    expectile: 0.85
    exp_adv_clip: 100.0
    # DEVIATION (docs/deviations.md "Deviations from the paper, and why (measured)"): the policy does not
    # see the "action to be performed" (state part 5, columns 27-29); the critics see the whole 30-value
    # state.
    # With it, the policy copies its previous action and the integrated compensation drifts.
    # Ablation paper_actor_state restores the paper's policy input.
    actor_exclude_obs: [action_to_perform]

evaluate:
  controllers: [open_loop, open_loop_tension, behaviour_max, drl]  # behaviour_max: eq. 14 at m_max (ceiling)
  sets: [val]                   # simulation trajectory sets evaluated (Fig. 8)
  episodes: 1                   # per trajectory, controller, policy and seed (policy mean action)
  fk_max_iter: 100              # forward kinematics (Levenberg-Marquardt), Fig. 11
  fk_tol: 1.0e-12

lab:
  source: emulated              # emulated | replay | live
  replay_dir: null              # replay: folder with TwinCAT Scope CSV + Vicon Nexus CSV logs
  match:                        # §4.2 timeline matching
    threshold_mm: 0.15
    search_before_ms: 700
    search_after_ms: 300
    window_s: 1.0
    max_cost_mm: 2.0            # reject a match whose mean distance after the offset exceeds this
  rest_s: 1.0                   # robot at rest before and after each motion (the logs cover it)
  scope_sample_ms: 10           # TwinCAT Scope sample time (a multiple of the 2 ms task)
  timing_adjustment: true       # §3.2-3.3 one-cycle action delay + policy-loop timeline matching
  emulated:                     # emulated lab: TwinCAT-like 2 ms task + Vicon-like recorder on its own clock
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
