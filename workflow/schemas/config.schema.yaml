# JSON Schema (2020-12) of the cdprl configuration. Every object is closed (additionalProperties: false) so a
# misspelt key is an error. `default:` values are filled in by cdprl.config.load_config (and by Snakemake's
# validate). Cross-field checks (durations = steps x dt_action, ...) are in cdprl.config.check_consistency.
$schema: "https://json-schema.org/draft/2020-12/schema"
$id: "https://github.com/cdprl/cdprl/workflow/schemas/config.schema.yaml"
title: cdprl workflow configuration
type: object
additionalProperties: false
required: [robot, lab_robot, seeds, trajectories, collect, iql, evaluate]

$defs:
  vec3:
    unit: "m"
    description: a 3-vector [x, y, z] in metres, relative to the robot's home pose
    type: array
    items: {type: number}
    minItems: 3
    maxItems: 3
  pos_time:
    unit: "s"
    description: a duration in seconds (> 0)
    type: number
    exclusiveMinimum: 0
  range2:
    description: "[low, high]"
    type: array
    items: {type: number}
    minItems: 2
    maxItems: 2
  gen_name:
    description: a held-out trajectory's name (unique in the generalisation section)
    type: string
    pattern: "^[A-Za-z0-9_]+$"
  robot_name:
    description: robot model NAME (config/robots/NAME.yaml) or a path to a robot YAML
    type: string
    minLength: 1
  state_column:
    description: a column of the (extended) observation, by index or by the name of a state part or feature (cdprl.state)
    anyOf:
      - {type: integer, minimum: 0}
      - enum: [encoders_prev, encoders, reference, tensions, action_to_perform, enc_delta, xyz_delta]
  iql_overrides:
    source: "Table 1, §3.5, §3.9 (IQL)"
    unset: "the preset's (cdprl.iql.PRESETS)"
    description: overrides of a cdprl.iql preset (IQLConfig field names); unset keys keep the preset's value
    type: object
    additionalProperties: false
    properties:
      policy_lr: {type: number, exclusiveMinimum: 0, description: "learning rate of the policy network", source: "Table 1"}
      value_lr: {type: number, exclusiveMinimum: 0, description: "lr of the Q and V networks", source: "Table 1"}
      policy_update_period: {type: integer, minimum: 1, description: "the policy is updated every N critic updates", source: "§3.5, Table 1"}
      discount: {type: number, minimum: 0, maximum: 1, description: "discount factor gamma", source: "Table 1"}
      beta: {type: number, exclusiveMinimum: 0, description: "advantage weight of the policy extraction (see beta_convention)", source: "Table 1, §3.9"}
      beta_convention: {enum: [inverse_temperature, temperature], description: "exp(beta A) (inverse_temperature, the IQL paper) or exp(A / beta) (temperature, rlkit)", source: "the paper leaves it open; ablation beta_temperature"}
      expectile: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, description: "expectile tau of the V loss", source: "Table 1"}
      exp_adv_clip: {type: number, exclusiveMinimum: 0, description: "upper clip of the advantage weight", source: "IQL reference implementations"}
      policy_extraction: {enum: [awr, ddpg_bc], description: "policy extraction from the critics: awr (advantage-weighted regression, the paper's) or ddpg_bc (maximise Q with a behaviour-cloning term)", source: "awr: IQL paper eq. 7; ddpg_bc: Park et al. 2024, TD3+BC normalisation"}
      bc_alpha: {type: number, minimum: 0, description: "ddpg_bc's behaviour-cloning weight on E|mu(s) - a|^2 beside -Q scaled by the mean |advantage|", source: "TD3+BC (Fujimoto and Gu 2021): alpha = 2.5 on the normalised Q term, i.e. 0.4 here"}
      target_tau: {type: number, exclusiveMinimum: 0, maximum: 1, description: "Polyak rate of the target Q networks", source: "IQL reference implementations"}
      update_order: {enum: [jax, rlkit], description: "order of the V, Q and policy updates within a step: jax (the IQL paper's code) or rlkit", source: "IQL reference implementations"}
      gemm_precision: {enum: [fp32, bf16x3], description: "the IQL update's GEMMs: fp32, or bf16x3 (each operand split into two bf16 parts, three bf16 products accumulated in fp32; for CPUs with bf16 units, AMX: slower than fp32 without them, see docs/benchmarks.md)", source: "implementation choice"}
      normalize_observations: {type: boolean, description: "standardise observations with the dataset's mean and standard deviation", source: "implementation choice"}
      actor_exclude_obs:
        description: "observation columns the policy does not see (the critics see all): indices or names of state parts and features (cdprl.state: encoders_prev, encoders, reference, tensions, action_to_perform, enc_delta, xyz_delta); [action_to_perform] = the action to be performed"
        type: array
        items: {$ref: "#/$defs/state_column"}
        uniqueItems: true
      critic_exclude_obs:
        description: "observation columns Q1, Q2 and V do not see (default none): indices or names of state parts and features (cdprl.state)"
        type: array
        items: {$ref: "#/$defs/state_column"}
        uniqueItems: true
      obs_features:
        description: "derived features appended to the 30-value state (cdprl.features): enc_delta = encoders at t_k - at t_{k-1} (8 columns), xyz_delta = J^+ enc_delta at the home pose (3 columns, the commanded displacement); appended in the listed order from column 30; the exclude lists index into the extended vector"
        type: array
        items: {enum: [enc_delta, xyz_delta]}
        uniqueItems: true
      actor_gain:
        description: "gain head: a derived feature of obs_features with one column per action (xyz_delta); the policy's mean is actor_gain_max tanh(f(s)) x that feature / the action bound, a per-axis gain on the motion (default none: the paper's tanh mean)"
        enum: [xyz_delta]
      actor_gain_max:
        description: bound of the gain head's per-axis gain (dimensionless)
        type: number
        exclusiveMinimum: 0
      actor_hidden:
        description: "the policy's hidden widths when they differ from iql.hidden (the critics'); [] = a policy linear in its inputs (with actor_gain: a gain affine in the state)"
        type: array
        items: {type: integer, minimum: 1}
  iql_experiment_overrides:
    source: "Table 1, §4 (IQL)"
    unset: "the preset's (cdprl.iql.PRESETS)"
    description: >-
      iql_overrides (the same keys, keep the two lists equal) and the learner of the experiment policy
    type: object
    additionalProperties: false
    properties:
      policy_lr: {type: number, exclusiveMinimum: 0, description: "learning rate of the policy network", source: "Table 1"}
      value_lr: {type: number, exclusiveMinimum: 0, description: "lr of the Q and V networks", source: "Table 1"}
      policy_update_period: {type: integer, minimum: 1, description: "the policy is updated every N critic updates", source: "§3.5, Table 1"}
      discount: {type: number, minimum: 0, maximum: 1, description: "discount factor gamma", source: "Table 1"}
      beta: {type: number, exclusiveMinimum: 0, description: "advantage weight of the policy extraction (see beta_convention)", source: "Table 1, §3.9"}
      beta_convention: {enum: [inverse_temperature, temperature], description: "exp(beta A) (inverse_temperature, the IQL paper) or exp(A / beta) (temperature, rlkit)", source: "the paper leaves it open; ablation beta_temperature"}
      expectile: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, description: "expectile tau of the V loss", source: "Table 1"}
      exp_adv_clip: {type: number, exclusiveMinimum: 0, description: "upper clip of the advantage weight", source: "IQL reference implementations"}
      policy_extraction: {enum: [awr, ddpg_bc], description: "policy extraction from the critics: awr (advantage-weighted regression, the paper's) or ddpg_bc (maximise Q with a behaviour-cloning term)", source: "awr: IQL paper eq. 7; ddpg_bc: Park et al. 2024, TD3+BC normalisation"}
      bc_alpha: {type: number, minimum: 0, description: "ddpg_bc's behaviour-cloning weight on E|mu(s) - a|^2 beside -Q scaled by the mean |advantage|", source: "TD3+BC (Fujimoto and Gu 2021): alpha = 2.5 on the normalised Q term, i.e. 0.4 here"}
      target_tau: {type: number, exclusiveMinimum: 0, maximum: 1, description: "Polyak rate of the target Q networks", source: "IQL reference implementations"}
      update_order: {enum: [jax, rlkit], description: "order of the V, Q and policy updates within a step: jax (the IQL paper's code) or rlkit", source: "IQL reference implementations"}
      gemm_precision: {enum: [fp32, bf16x3], description: "the IQL update's GEMMs: fp32, or bf16x3 (each operand split into two bf16 parts, three bf16 products accumulated in fp32; for CPUs with bf16 units, AMX: slower than fp32 without them, see docs/benchmarks.md)", source: "implementation choice"}
      normalize_observations: {type: boolean, description: "standardise observations with the dataset's mean and standard deviation", source: "implementation choice"}
      actor_exclude_obs:
        description: "observation columns the policy does not see (the critics see all): indices or names of state parts and features (cdprl.state: encoders_prev, encoders, reference, tensions, action_to_perform, enc_delta, xyz_delta); [action_to_perform] = the action to be performed"
        type: array
        items: {$ref: "#/$defs/state_column"}
        uniqueItems: true
      critic_exclude_obs:
        description: "observation columns Q1, Q2 and V do not see (default none): indices or names of state parts and features (cdprl.state)"
        type: array
        items: {$ref: "#/$defs/state_column"}
        uniqueItems: true
      obs_features:
        description: "derived features appended to the 30-value state (cdprl.features): enc_delta = encoders at t_k - at t_{k-1} (8 columns), xyz_delta = J^+ enc_delta at the home pose (3 columns, the commanded displacement); appended in the listed order from column 30; the exclude lists index into the extended vector"
        type: array
        items: {enum: [enc_delta, xyz_delta]}
        uniqueItems: true
      actor_gain:
        description: "gain head: a derived feature of obs_features with one column per action (xyz_delta); the policy's mean is actor_gain_max tanh(f(s)) x that feature / the action bound, a per-axis gain on the motion (default none: the paper's tanh mean)"
        enum: [xyz_delta]
      actor_gain_max:
        description: bound of the gain head's per-axis gain (dimensionless)
        type: number
        exclusiveMinimum: 0
      actor_hidden:
        description: "the policy's hidden widths when they differ from iql.hidden (the critics'); [] = a policy linear in its inputs (with actor_gain: a gain affine in the state)"
        type: array
        items: {type: integer, minimum: 1}
      learner:
        source: "study H3 (other offline-RL algorithms)"
        description: >-
          cdprl (our IQL, cdprl train) or d3rlpy's IQL, TD3+BC or CQL (cdprl train-d3rlpy, steps = epochs x
          steps_per_epoch; policy_lr, value_lr, discount, target_tau, actor_exclude_obs and
          normalize_observations apply to all three, expectile, beta, exp_adv_clip to d3rlpy's IQL)
        enum: [cdprl, d3rlpy_iql, d3rlpy_td3bc, d3rlpy_cql]
        default: cdprl
      d3rlpy:
        source: "study H3 (other offline-RL algorithms)"
        description: d3rlpy config fields for the d3rlpy learners (e.g. conservative_weight), applied last
        type: object
        default: {}
  sim_collect:
    description: "a simulation training set (eq. 14 rollouts)"
    type: object
    additionalProperties: false
    required: [repeats]
    properties:
      repeats: {type: integer, minimum: 1, description: episodes per training trajectory, source: "§3.5 (800 episodes per set)"}
      steps: {type: integer, minimum: 1, default: 300, description: actions per episode, source: "§3.5 (3 s episodes)"}
      dt_dynamics: {$ref: "#/$defs/pos_time", description: "plant integration step [s]", source: "§3.5"}
      dt_action: {$ref: "#/$defs/pos_time", default: 0.01, description: "action interval [s]", source: "§3.1, §3.5"}
      m_range: {$ref: "#/$defs/range2", description: "eq. (14): m per episode on [low, high]", unit: "s^2", source: "§3.5 eq. (14)"}
      eta: {type: number, minimum: 0, default: 0.03, description: "eq. (14): eta per action on [-eta, eta]", source: "§3.5 eq. (14)"}
      m_redraw_cycles:
        source: "study H2 (exploration within an episode)"
        description: "beyond eq. (14): m redrawn every N action cycles (0 = once per episode, the paper)"
        type: integer
        minimum: 0
        default: 0
      m_walk_frac:
        source: "study H2 (exploration within an episode)"
        description: "beyond eq. (14): m follows a random walk, step sigma = this x the half-width of m_range per action cycle (0 = off); exclusive with m_redraw_cycles"
        type: number
        minimum: 0
        default: 0.0
      shards: {type: integer, minimum: 1, default: 1, description: dataset shards (parallel collect jobs), source: "workflow parallelism; shard k uses collect.seed + k"}

properties:
  outdir:
    source: "workflow"
    description: folder for every output; ablations use results/ablations/NAME
    type: string
    minLength: 1
    default: results
  adopt_trainings:
    source: "workflow"
    description: >-
      a folder laid out as outdir (a results tree, or a results record's outputs/) whose finished trainings
      are copied instead of retrained when each is this very training: same config, dataset, training code
      and torch (cdprl.adopt; anything else trains, saying why in the job's log)
    type: [string, "null"]
    minLength: 1
    default: null
  robot: {$ref: "#/$defs/robot_name", default: ipanema2_caspr, description: simulation robot, source: "§3.5 (CASPR IPAnema 2)"}
  lab_robot: {$ref: "#/$defs/robot_name", default: ipanema2_lab, description: experiment robot, source: "§4 (the measured IPAnema 2)"}
  seeds:
    source: "reproduction: one policy per seed"
    description: training / evaluation seeds
    type: array
    items: {type: integer, minimum: 0}
    minItems: 1
    uniqueItems: true

  mdp:
    description: "the Markov decision process of the compensation"
    source: "§3.4"
    type: object
    additionalProperties: false
    default: {}
    properties:
      action_bound_m: {type: number, exclusiveMinimum: 0, maximum: 3.0e-4, default: 3.0e-4, description: "bound of |act| per axis, mapped to [-1, 1]; at most the PLC program's per-action limit (0.3 mm, cdprl.hardware.safety.PLC_LIMITS): the config may only lower it"}
      reward_action_weight: {type: number, minimum: 0, default: 10.0, description: "c in r = -||p - p_ref|| - c act^T act (eq. 10)", unit: "1/m", source: "§3.4 eq. (10)"}
      action_delay_cycles: {type: integer, minimum: 1, default: 1, description: "an action executes this many action cycles after it is computed", source: "§3.1-3.2"}

  plant:
    description: "the simulated robot (Exudyn multibody model)"
    source: "§3.5"
    type: object
    additionalProperties: false
    default: {}
    properties:
      mode: {enum: [elastic, flexible], default: elastic, description: "elastic: axially elastic straight cables; flexible: ANCF cable elements"}
      ancf_elements: {type: integer, minimum: 1, maximum: 64, default: 4, description: "ANCF elements per cable (flexible mode)"}
      reality: {type: boolean, default: true, description: reality gap on (true) or nominal plant (false), source: "reproduction: the robot file's reality gap"}

  feasibility:
    description: "tension feasibility of every configured trajectory (rule robot)"
    source: "reproduction check of §3.5's trajectories"
    type: object
    additionalProperties: false
    default: {}
    properties:
      require: {enum: [closed_form, improved_closed_form, none], default: closed_form, description: "rule robot fails unless every trajectory is feasible with this method (none: no check)"}

  trajectories:
    description: "reference trajectories; every point relative to the robot's home pose"
    source: "§3.5, Fig. 7; §4.1, Fig. 10"
    type: object
    additionalProperties: false
    required: [linear, circular, experiment]
    properties:
      linear:
        description: "straight lines from one start point, quintic profile"
        source: "§3.5, Fig. 7"
        type: object
        additionalProperties: false
        required: [train_ends, val_ends]
        properties:
          start: {$ref: "#/$defs/vec3", default: [0.0, 0.0, 0.0], description: "start point of every line"}
          duration_s: {$ref: "#/$defs/pos_time", default: 3.0, description: "duration of a line = collect.linear.steps x dt_action (one episode)"}
          train_ends: {type: array, items: {$ref: "#/$defs/vec3"}, minItems: 1, description: "end points of the training lines", unit: "m"}
          val_ends: {type: array, items: {$ref: "#/$defs/vec3"}, minItems: 1, description: "end points of the validation lines", unit: "m"}
      circular:
        description: "circles in the OXY plane at home height"
        source: "§3.5 eq. (13)"
        type: object
        additionalProperties: false
        required: [train_radii, val_radii]
        properties:
          centre: {$ref: "#/$defs/vec3", default: [0.0, 0.0, 0.0], description: "centre of every circle"}
          train_radii: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 1, description: "radii of the training circles", unit: "m"}
          directions:
            description: "directions of each training radius"
            type: array
            items: {enum: [ccw, cw]}
            minItems: 1
            uniqueItems: true
            default: [ccw, cw]
          val_radii: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 1, description: "radii of the validation circles", unit: "m"}
          val_directions:
            description: "directions of each validation radius"
            type: array
            items: {enum: [ccw, cw]}
            minItems: 1
            uniqueItems: true
            default: [ccw, cw]
          start_angle_rad: {type: number, default: 0.0, description: "start angle a0; an episode starts at rest at centre + r (cos a0, sin a0, 0)"}
          sweep_rad: {type: number, exclusiveMinimum: 0, maximum: 6.283185307179586, default: 3.141592653589793, description: "angle swept in one episode (quintic angle profile)", source: "reproduction: half a circle per 3 s episode keeps the speeds feasible"}
          duration_s: {$ref: "#/$defs/pos_time", default: 3.0, description: "duration of a circle = collect.circular.steps x dt_action (one episode)"}
      experiment:
        description: "the lab's training paths and test line"
        source: "§4.1, Fig. 10"
        type: object
        additionalProperties: false
        required: [paths, test_line]
        properties:
          start: {$ref: "#/$defs/vec3", default: [0.0, 0.0, 0.0], description: "start point of every path"}
          dwell_s: {type: number, minimum: 0, default: 1.0, description: "stop between two parts [s]"}
          paths:
            description: "training paths of quintic parts with stops, the last part homing"
            source: "§4.1 (drawn only, Fig. 10b: the points are a reproduction choice)"
            type: array
            minItems: 1
            items:
              type: object
              additionalProperties: false
              required: [name, parts, homing_s]
              properties:
                name: {type: string, pattern: "^[A-Za-z0-9_]+$", description: "path name (unique)"}
                parts:
                  description: "the path's parts, in order"
                  type: array
                  minItems: 1
                  items:
                    type: object
                    additionalProperties: false
                    required: [to, duration_s]
                    properties:
                      to: {$ref: "#/$defs/vec3", description: "end point of the part"}
                      duration_s: {$ref: "#/$defs/pos_time", description: "duration of the part"}
                homing_s: {$ref: "#/$defs/pos_time", description: "duration of the last part, back home [s]"}
          test_line:
            description: "the test line"
            source: "§4.3, Fig. 10"
            type: object
            additionalProperties: false
            required: [end, duration_s]
            properties:
              start: {$ref: "#/$defs/vec3", default: [0.0, 0.0, 0.0], description: "start point"}
              end: {$ref: "#/$defs/vec3", description: "end point"}
              duration_s: {$ref: "#/$defs/pos_time", description: "duration of the move"}
              hold_s: {type: number, minimum: 0, default: 1.0, description: "stay at the end point (the end-point error is read after the move)"}

  collect:
    description: "behaviour-policy rollouts, the offline-RL datasets"
    source: "§3.5 eq. (14), §4.1 eq. (15)"
    type: object
    additionalProperties: false
    required: [linear, circular, experiment]
    properties:
      seed: {type: integer, minimum: 0, default: 1000, description: "dataset seed; shard k uses seed + k", source: "reproduction"}
      distribution: {enum: [truncnorm, uniform], default: truncnorm, description: "distribution of m and eta on their ranges (the paper's truncated distribution [32], or uniform)"}
      truncnorm_sigma_frac: {type: number, exclusiveMinimum: 0, default: 0.5, description: "truncnorm: mean = range centre, sigma = this x half-width", source: "reproduction: the paper gives no sigma"}
      linear:
        description: "the linear training set"
        $ref: "#/$defs/sim_collect"
        properties:
          dt_dynamics: {default: 0.01}
          m_range: {default: [0.0, 1.2e-4]}
      circular:
        description: "the circular training set"
        $ref: "#/$defs/sim_collect"
        properties:
          dt_dynamics: {default: 0.002}
          m_range: {default: [0.0, 2.0e-5]}
      experiment:
        description: "the lab recordings (eq. 15 rollouts through the PLC link)"
        source: "§4.1 eq. (15)"
        type: object
        additionalProperties: false
        required: [repeats]
        properties:
          repeats: {type: integer, minimum: 1, default: 50, description: "episodes per training path"}
          dt_plc: {$ref: "#/$defs/pos_time", default: 0.002, description: "PLC cycle", source: "§3.2"}
          dt_action: {$ref: "#/$defs/pos_time", default: 0.04, description: "action interval", source: "§3.2-3.3"}
          segments: {type: integer, minimum: 1, default: 20, description: "an action executes in this many segments = dt_action / dt_plc", source: "eq. (16)"}
          m_range: {$ref: "#/$defs/range2", default: [-0.02, 0.02], description: "eq. (15): m_j per episode and axis on [low, high]"}
          eta_frac: {type: number, minimum: 0, default: 0.1, description: "eq. (15): eta_j per action on [-f m_j dx_j, f m_j dx_j], f = this"}
          m_redraw_cycles:
            source: "study H2 (exploration within an episode)"
            description: "beyond eq. (15): m redrawn every N action cycles (0 = once per episode, the paper)"
            type: integer
            minimum: 0
            default: 0
          m_walk_frac:
            source: "study H2 (exploration within an episode)"
            description: "beyond eq. (15): m follows a random walk, step sigma = this x the half-width of m_range per action cycle (0 = off); exclusive with m_redraw_cycles"
            type: number
            minimum: 0
            default: 0.0
          shards: {type: integer, minimum: 1, default: 1, description: "recording shards (parallel lab jobs); shard k uses collect.seed + k", source: "workflow parallelism"}

  iql:
    description: "offline RL training (implicit Q-learning)"
    source: "Table 1, §3.9"
    type: object
    additionalProperties: false
    required: [epochs, steps_per_epoch]
    properties:
      epochs: {type: integer, minimum: 1, description: "training epochs"}
      steps_per_epoch: {type: integer, minimum: 1, description: "gradient steps per epoch"}
      batch_size: {type: integer, minimum: 1, default: 512, description: "minibatch size"}
      hidden: {type: array, items: {type: integer, minimum: 1}, minItems: 1, default: [256, 256], description: "hidden layer widths of every network (policy, Q1, Q2, V)"}
      torch_threads: {type: integer, minimum: 1, default: 1, description: "torch threads per training job (fixed, not snakemake's threads, for bit-identical results)", source: "reproducibility"}
      device:
        source: "paper-scale runtime"
        description: "torch device of every training job (cdprl IQL and the d3rlpy learners): cpu, cuda (the current GPU) or cuda:N; cuda needs a CUDA build of torch (envs/requirements-cuda.txt) and a visible GPU, else the job stops with an error (no fallback to cpu). Same seed, same bits on cpu; on cuda the same only on the same GPU, driver and torch; policies load on cpu either way"
        type: string
        pattern: "^(cpu|cuda(:[0-9]+)?)$"
        default: cpu
      policies:
        description: "simulation policy name -> the datasets it is trained on"
        source: "§3.5 (linear, circular, combined)"
        type: object
        default: {linear: [linear], circular: [circular], combined: [linear, circular]}
        propertyNames: {pattern: "^[A-Za-z0-9_]+$"}
        additionalProperties:
          description: "the datasets the policy NAME is trained on"
          type: array
          items: {enum: [linear, circular]}
          minItems: 1
          uniqueItems: true
      sim: {$ref: "#/$defs/iql_overrides", default: {}}
      experiment: {$ref: "#/$defs/iql_experiment_overrides", default: {}, source: "Table 1, §4"}

  evaluate:
    description: "simulation evaluation of the controllers and policies"
    source: "§3.8, Fig. 8, Fig. 11"
    type: object
    additionalProperties: false
    properties:
      plant_mode:
        source: "ablation flexible_plant"
        enum: [elastic, flexible, null]
        default: null
        description: plant the evaluation runs on (null = plant.mode); flexible_plant ablation = train elastic, evaluate flexible
      controllers:
        description: "controllers evaluated; behaviour_max = eq. (14) at the top of m's range without noise (a ceiling, beyond the paper)"
        type: array
        items: {enum: [open_loop, open_loop_tension, behaviour_max, drl]}
        minItems: 1
        uniqueItems: true
        default: [open_loop, open_loop_tension, drl]
      sets:
        description: "trajectory sets evaluated"
        type: array
        items: {enum: [train, val]}
        minItems: 1
        uniqueItems: true
        default: [val]
      episodes: {type: integer, minimum: 1, default: 1, description: "episodes per trajectory, controller, policy and seed (the policy's mean action)"}
      fk_max_iter: {type: integer, minimum: 1, default: 100, description: "forward kinematics (Levenberg-Marquardt): iteration limit", source: "§4.4, Fig. 11 (position estimation)"}
      fk_tol: {type: number, exclusiveMinimum: 0, default: 1.0e-12, description: "forward kinematics (Levenberg-Marquardt): convergence tolerance", source: "§4.4, Fig. 11 (position estimation)"}

  lab:
    description: "the experiment stage: PLC link, motion capture, timeline matching"
    source: "§4"
    type: object
    additionalProperties: false
    default: {}
    properties:
      source: {enum: [emulated, replay, live], default: emulated, description: "emulated (TwinCAT-like task and Vicon-like recorder), replay (recorded logs) or live (ADS link)", source: "reproduction: no lab here"}
      replay_dir: {type: ["string", "null"], default: null, description: "replay: folder with the TwinCAT Scope CSV and Vicon Nexus CSV logs", source: "reproduction"}
      match:
        description: "timeline matching of each Vicon log to its Scope log"
        source: "§4.2"
        type: object
        additionalProperties: false
        default: {}
        properties:
          threshold_mm: {type: number, exclusiveMinimum: 0, default: 0.15, description: "motion-onset threshold"}
          search_before_ms: {type: number, minimum: 0, default: 700, description: "offset search window before the nominal onset"}
          search_after_ms: {type: number, minimum: 0, default: 300, description: "offset search window after the nominal onset"}
          window_s: {$ref: "#/$defs/pos_time", default: 1.0, description: "matched window after the onset"}
          max_cost_mm: {type: number, exclusiveMinimum: 0, default: 2.0, description: "reject a match whose mean distance after the offset exceeds this", source: "reproduction"}
      min_good_fraction:
        source: "reproduction"
        type: number
        minimum: 0
        maximum: 1
        default: 0.5
        description: the experiment dataset is built if at least this fraction of the episodes reads and matches
      rest_s: {type: number, minimum: 0, default: 1.0, description: "rest before and after each motion [s]", source: "reproduction: the logs cover the rest"}
      scope_sample_ms: {type: number, exclusiveMinimum: 0, default: 10, description: "TwinCAT Scope sample time (a multiple of the 2 ms task)", source: "§4.2"}
      timing_adjustment: {type: boolean, default: true, description: paper 3.2-3.3 action timing, source: "§3.2-3.3"}
      emulated:
        description: "the emulated lab: a TwinCAT-like 2 ms task and a Vicon-like recorder on its own clock"
        source: "reproduction: an emulation of §4's hardware"
        type: object
        additionalProperties: false
        default: {}
        properties:
          vicon_rate_hz: {type: number, exclusiveMinimum: 0, default: 100, description: "motion-capture frame rate"}
          vicon_noise_mm: {type: number, minimum: 0, default: 0.2, description: "motion-capture position noise (standard deviation)"}
          ads_latency_ms: {$ref: "#/$defs/range2", default: [13, 17], description: "ADS round-trip latency, drawn on [low, high]"}
          policy_ms: {type: number, minimum: 0, default: 0.5, description: "network forward pass on the host (modelled)"}
          start_offset_s: {$ref: "#/$defs/range2", default: [-0.5, 0.2], description: "Vicon log time minus Scope log time, drawn per episode on [low, high] (> 0: Vicon started first)"}
          clock_drift_ppm: {type: number, default: 20.0, description: "drift of the recorder's clock against the PLC's"}
      live:
        description: "the live ADS link to a TwinCAT PLC"
        source: "hardware interface (unused here)"
        type: object
        additionalProperties: false
        default: {}
        properties:
          ams_net_id: {type: string, default: "", description: "AMS Net ID of the PLC"}
          host: {type: string, default: "", description: "host name or address of the PLC"}
          port: {type: integer, minimum: 1, maximum: 65535, default: 851, description: "ADS port (851: the first PLC runtime)"}
          deadline_ms: {type: number, exclusiveMinimum: 0, default: 40, description: "per-action deadline; a missed one holds the compensation"}

  generalisation:
    source: "beyond the paper: held-out generalisation"
    description: >-
      held-out trajectories and true payloads for the generalisation stage (every controller, no retraining);
      points relative to the evaluated robot's home; entry names default to gen_lab_K, gen_line_K, gen_arc_K
    type: object
    additionalProperties: false
    default: {}
    properties:
      payload_rel:
        description: true payload relative to the nominal mass; replaces the evaluated robot's reality.payload.rel (plant only)
        type: array
        items: {type: number, exclusiveMinimum: -1}
        minItems: 1
        uniqueItems: true
        default: [0.0]
      lab_lines:
        description: lines on the lab robot through the PLC link, scored from the matched Vicon log like the test line
        type: array
        default: []
        items:
          type: object
          additionalProperties: false
          required: [end, duration_s]
          properties:
            name: {$ref: "#/$defs/gen_name"}
            start: {$ref: "#/$defs/vec3", default: [0.0, 0.0, 0.0]}
            end: {$ref: "#/$defs/vec3"}
            duration_s: {$ref: "#/$defs/pos_time"}
            hold_s: {type: number, minimum: 0, default: 1.0, description: "stay at the end point [s]"}
      sim_lines:
        description: lines on the simulation robot (linear timing), scored like the validation trajectories
        type: array
        default: []
        items:
          type: object
          additionalProperties: false
          required: [end]
          properties:
            name: {$ref: "#/$defs/gen_name"}
            start: {$ref: "#/$defs/vec3", default: [0.0, 0.0, 0.0]}
            end: {$ref: "#/$defs/vec3"}
            duration_s: {$ref: "#/$defs/pos_time", default: 3.0}
      sim_arcs:
        description: horizontal arcs on the simulation robot (circular timing), start at centre + (r cos a0, r sin a0, 0)
        type: array
        default: []
        items:
          type: object
          additionalProperties: false
          required: [radius]
          properties:
            name: {$ref: "#/$defs/gen_name"}
            centre: {$ref: "#/$defs/vec3", default: [0.0, 0.0, 0.0]}
            radius: {type: number, exclusiveMinimum: 0, description: "arc radius", unit: "m"}
            direction: {enum: [ccw, cw], default: ccw, description: "direction of motion"}
            start_angle_rad: {type: number, default: 0.0, description: "start angle a0"}
            sweep_rad: {type: number, exclusiveMinimum: 0, maximum: 6.283185307179586, default: 3.141592653589793, description: "angle swept (quintic angle profile)"}
            duration_s: {$ref: "#/$defs/pos_time", default: 3.0}

  figures:
    description: "figures and the claims summary"
    source: "reproduction output"
    type: object
    additionalProperties: false
    default: {}
    properties:
      dpi: {type: integer, minimum: 30, maximum: 1200, default: 150, description: "PNG resolution", unit: "dpi"}
      c1_close_frac:
        type: number
        exclusiveMinimum: 0
        default: 0.2
        description: claim C1 in summary.md - the combined policy is "close" to a specialist if its RMS is at most this fraction above
