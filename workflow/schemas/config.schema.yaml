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
    description: a 3-vector [x, y, z] in metres, relative to the robot's home pose
    type: array
    items: {type: number}
    minItems: 3
    maxItems: 3
  pos_time:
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
  iql_overrides:
    description: overrides of a cdprl.iql preset (IQLConfig field names); unset keys keep the preset's value
    type: object
    additionalProperties: false
    properties:
      policy_lr: {type: number, exclusiveMinimum: 0}
      value_lr: {type: number, exclusiveMinimum: 0, description: "lr of the Q and V networks"}
      policy_update_period: {type: integer, minimum: 1}
      discount: {type: number, minimum: 0, maximum: 1}
      beta: {type: number, exclusiveMinimum: 0}
      beta_convention: {enum: [inverse_temperature, temperature]}
      expectile: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      exp_adv_clip: {type: number, exclusiveMinimum: 0}
      target_tau: {type: number, exclusiveMinimum: 0, maximum: 1}
      update_order: {enum: [jax, rlkit]}
      normalize_observations: {type: boolean}
      actor_exclude_obs:
        description: observation columns the policy does not see (the critics see all); [27, 28, 29] = the action to be performed
        type: array
        items: {type: integer, minimum: 0}
        uniqueItems: true
      critic_exclude_obs:
        description: observation columns Q1, Q2 and V do not see (default none)
        type: array
        items: {type: integer, minimum: 0}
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
  iql_experiment_overrides:
    description: >-
      iql_overrides (the same keys, keep the two lists equal) and the learner of the experiment policy
    type: object
    additionalProperties: false
    properties:
      policy_lr: {type: number, exclusiveMinimum: 0}
      value_lr: {type: number, exclusiveMinimum: 0, description: "lr of the Q and V networks"}
      policy_update_period: {type: integer, minimum: 1}
      discount: {type: number, minimum: 0, maximum: 1}
      beta: {type: number, exclusiveMinimum: 0}
      beta_convention: {enum: [inverse_temperature, temperature]}
      expectile: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1}
      exp_adv_clip: {type: number, exclusiveMinimum: 0}
      target_tau: {type: number, exclusiveMinimum: 0, maximum: 1}
      update_order: {enum: [jax, rlkit]}
      normalize_observations: {type: boolean}
      actor_exclude_obs:
        description: observation columns the policy does not see (the critics see all); [27, 28, 29] = the action to be performed
        type: array
        items: {type: integer, minimum: 0}
        uniqueItems: true
      critic_exclude_obs:
        description: observation columns Q1, Q2 and V do not see (default none)
        type: array
        items: {type: integer, minimum: 0}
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
      learner:
        description: >-
          cdprl (our IQL, cdprl train) or d3rlpy's IQL, TD3+BC or CQL (cdprl train-d3rlpy, steps = epochs x
          steps_per_epoch; policy_lr, value_lr, discount, target_tau, actor_exclude_obs and
          normalize_observations apply to all three, expectile, beta, exp_adv_clip to d3rlpy's IQL)
        enum: [cdprl, d3rlpy_iql, d3rlpy_td3bc, d3rlpy_cql]
        default: cdprl
      d3rlpy:
        description: d3rlpy config fields for the d3rlpy learners (e.g. conservative_weight), applied last
        type: object
        default: {}
  sim_collect:
    type: object
    additionalProperties: false
    required: [repeats]
    properties:
      repeats: {type: integer, minimum: 1, description: episodes per training trajectory}
      steps: {type: integer, minimum: 1, default: 300, description: actions per episode}
      dt_dynamics: {$ref: "#/$defs/pos_time", description: "plant integration step [s]"}
      dt_action: {$ref: "#/$defs/pos_time", default: 0.01, description: "action interval [s]"}
      m_range: {$ref: "#/$defs/range2", description: "eq. (14): m per episode on [low, high]"}
      eta: {type: number, minimum: 0, default: 0.03, description: "eq. (14): eta per action on [-eta, eta]"}
      m_redraw_cycles:
        description: "beyond eq. (14): m redrawn every N action cycles (0 = once per episode, the paper)"
        type: integer
        minimum: 0
        default: 0
      m_walk_frac:
        description: "beyond eq. (14): m follows a random walk, step sigma = this x the half-width of m_range per action cycle (0 = off); exclusive with m_redraw_cycles"
        type: number
        minimum: 0
        default: 0.0
      shards: {type: integer, minimum: 1, default: 1, description: dataset shards (parallel collect jobs)}

properties:
  outdir:
    description: folder for every output; ablations use results/ablations/NAME
    type: string
    minLength: 1
    default: results
  robot: {$ref: "#/$defs/robot_name", default: ipanema2_caspr, description: simulation robot}
  lab_robot: {$ref: "#/$defs/robot_name", default: ipanema2_lab, description: experiment robot}
  seeds:
    description: training / evaluation seeds
    type: array
    items: {type: integer, minimum: 0}
    minItems: 1
    uniqueItems: true

  mdp:
    type: object
    additionalProperties: false
    default: {}
    properties:
      action_bound_m: {type: number, exclusiveMinimum: 0, default: 3.0e-4}
      reward_action_weight: {type: number, minimum: 0, default: 10.0}
      action_delay_cycles: {type: integer, minimum: 1, default: 1}

  plant:
    type: object
    additionalProperties: false
    default: {}
    properties:
      mode: {enum: [elastic, flexible], default: elastic}
      ancf_elements: {type: integer, minimum: 1, maximum: 64, default: 4}
      reality: {type: boolean, default: true, description: reality gap on (true) or nominal plant (false)}

  feasibility:
    type: object
    additionalProperties: false
    default: {}
    properties:
      require: {enum: [closed_form, improved_closed_form, none], default: closed_form}

  trajectories:
    type: object
    additionalProperties: false
    required: [linear, circular, experiment]
    properties:
      linear:
        type: object
        additionalProperties: false
        required: [train_ends, val_ends]
        properties:
          start: {$ref: "#/$defs/vec3", default: [0.0, 0.0, 0.0]}
          duration_s: {$ref: "#/$defs/pos_time", default: 3.0}
          train_ends: {type: array, items: {$ref: "#/$defs/vec3"}, minItems: 1}
          val_ends: {type: array, items: {$ref: "#/$defs/vec3"}, minItems: 1}
      circular:
        type: object
        additionalProperties: false
        required: [train_radii, val_radii]
        properties:
          centre: {$ref: "#/$defs/vec3", default: [0.0, 0.0, 0.0]}
          train_radii: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 1}
          directions:
            type: array
            items: {enum: [ccw, cw]}
            minItems: 1
            uniqueItems: true
            default: [ccw, cw]
          val_radii: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 1}
          val_directions:
            type: array
            items: {enum: [ccw, cw]}
            minItems: 1
            uniqueItems: true
            default: [ccw, cw]
          start_angle_rad: {type: number, default: 0.0}
          sweep_rad: {type: number, exclusiveMinimum: 0, maximum: 6.283185307179586, default: 3.141592653589793}
          duration_s: {$ref: "#/$defs/pos_time", default: 3.0}
      experiment:
        type: object
        additionalProperties: false
        required: [paths, test_line]
        properties:
          start: {$ref: "#/$defs/vec3", default: [0.0, 0.0, 0.0]}
          dwell_s: {type: number, minimum: 0, default: 1.0, description: "stop between two parts [s]"}
          paths:
            type: array
            minItems: 1
            items:
              type: object
              additionalProperties: false
              required: [name, parts, homing_s]
              properties:
                name: {type: string, pattern: "^[A-Za-z0-9_]+$"}
                parts:
                  type: array
                  minItems: 1
                  items:
                    type: object
                    additionalProperties: false
                    required: [to, duration_s]
                    properties:
                      to: {$ref: "#/$defs/vec3"}
                      duration_s: {$ref: "#/$defs/pos_time"}
                homing_s: {$ref: "#/$defs/pos_time", description: "duration of the last part, back home [s]"}
          test_line:
            type: object
            additionalProperties: false
            required: [end, duration_s]
            properties:
              start: {$ref: "#/$defs/vec3", default: [0.0, 0.0, 0.0]}
              end: {$ref: "#/$defs/vec3"}
              duration_s: {$ref: "#/$defs/pos_time"}
              hold_s: {type: number, minimum: 0, default: 1.0}

  collect:
    type: object
    additionalProperties: false
    required: [linear, circular, experiment]
    properties:
      seed: {type: integer, minimum: 0, default: 1000}
      distribution: {enum: [truncnorm, uniform], default: truncnorm}
      truncnorm_sigma_frac: {type: number, exclusiveMinimum: 0, default: 0.5}
      linear:
        $ref: "#/$defs/sim_collect"
        properties:
          dt_dynamics: {default: 0.01}
          m_range: {default: [0.0, 1.2e-4]}
      circular:
        $ref: "#/$defs/sim_collect"
        properties:
          dt_dynamics: {default: 0.002}
          m_range: {default: [0.0, 2.0e-5]}
      experiment:
        type: object
        additionalProperties: false
        required: [repeats]
        properties:
          repeats: {type: integer, minimum: 1, default: 50}
          dt_plc: {$ref: "#/$defs/pos_time", default: 0.002}
          dt_action: {$ref: "#/$defs/pos_time", default: 0.04}
          segments: {type: integer, minimum: 1, default: 20}
          m_range: {$ref: "#/$defs/range2", default: [-0.02, 0.02]}
          eta_frac: {type: number, minimum: 0, default: 0.1}
          m_redraw_cycles:
            description: "beyond eq. (15): m redrawn every N action cycles (0 = once per episode, the paper)"
            type: integer
            minimum: 0
            default: 0
          m_walk_frac:
            description: "beyond eq. (15): m follows a random walk, step sigma = this x the half-width of m_range per action cycle (0 = off); exclusive with m_redraw_cycles"
            type: number
            minimum: 0
            default: 0.0
          shards: {type: integer, minimum: 1, default: 1}

  iql:
    type: object
    additionalProperties: false
    required: [epochs, steps_per_epoch]
    properties:
      epochs: {type: integer, minimum: 1}
      steps_per_epoch: {type: integer, minimum: 1}
      batch_size: {type: integer, minimum: 1, default: 512}
      hidden: {type: array, items: {type: integer, minimum: 1}, minItems: 1, default: [256, 256]}
      torch_threads: {type: integer, minimum: 1, default: 1}
      policies:
        type: object
        default: {linear: [linear], circular: [circular], combined: [linear, circular]}
        propertyNames: {pattern: "^[A-Za-z0-9_]+$"}
        additionalProperties:
          type: array
          items: {enum: [linear, circular]}
          minItems: 1
          uniqueItems: true
      sim: {$ref: "#/$defs/iql_overrides", default: {}}
      experiment: {$ref: "#/$defs/iql_experiment_overrides", default: {}}

  evaluate:
    type: object
    additionalProperties: false
    properties:
      plant_mode:
        enum: [elastic, flexible, null]
        default: null
        description: plant the evaluation runs on (null = plant.mode); flexible_plant ablation = train elastic, evaluate flexible
      controllers:
        type: array
        items: {enum: [open_loop, open_loop_tension, behaviour_max, drl]}
        minItems: 1
        uniqueItems: true
        default: [open_loop, open_loop_tension, drl]
      sets:
        type: array
        items: {enum: [train, val]}
        minItems: 1
        uniqueItems: true
        default: [val]
      episodes: {type: integer, minimum: 1, default: 1}
      fk_max_iter: {type: integer, minimum: 1, default: 100}
      fk_tol: {type: number, exclusiveMinimum: 0, default: 1.0e-12}

  lab:
    type: object
    additionalProperties: false
    default: {}
    properties:
      source: {enum: [emulated, replay, live], default: emulated}
      replay_dir: {type: ["string", "null"], default: null}
      match:
        type: object
        additionalProperties: false
        default: {}
        properties:
          threshold_mm: {type: number, exclusiveMinimum: 0, default: 0.15}
          search_before_ms: {type: number, minimum: 0, default: 700}
          search_after_ms: {type: number, minimum: 0, default: 300}
          window_s: {$ref: "#/$defs/pos_time", default: 1.0}
          max_cost_mm: {type: number, exclusiveMinimum: 0, default: 2.0}
      min_good_fraction:
        type: number
        minimum: 0
        maximum: 1
        default: 0.5
        description: the experiment dataset is built if at least this fraction of the episodes reads and matches
      rest_s: {type: number, minimum: 0, default: 1.0, description: "rest before and after each motion [s]"}
      scope_sample_ms: {type: number, exclusiveMinimum: 0, default: 10}
      timing_adjustment: {type: boolean, default: true, description: paper 3.2-3.3 action timing}
      emulated:
        type: object
        additionalProperties: false
        default: {}
        properties:
          vicon_rate_hz: {type: number, exclusiveMinimum: 0, default: 100}
          vicon_noise_mm: {type: number, minimum: 0, default: 0.2}
          ads_latency_ms: {$ref: "#/$defs/range2", default: [13, 17]}
          policy_ms: {type: number, minimum: 0, default: 0.5}
          start_offset_s: {$ref: "#/$defs/range2", default: [-0.5, 0.2]}
          clock_drift_ppm: {type: number, default: 20.0}
      live:
        type: object
        additionalProperties: false
        default: {}
        properties:
          ams_net_id: {type: string, default: ""}
          host: {type: string, default: ""}
          port: {type: integer, minimum: 1, maximum: 65535, default: 851}
          deadline_ms: {type: number, exclusiveMinimum: 0, default: 40}

  generalisation:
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
            radius: {type: number, exclusiveMinimum: 0}
            direction: {enum: [ccw, cw], default: ccw}
            start_angle_rad: {type: number, default: 0.0}
            sweep_rad: {type: number, exclusiveMinimum: 0, maximum: 6.283185307179586, default: 3.141592653589793}
            duration_s: {$ref: "#/$defs/pos_time", default: 3.0}

  figures:
    type: object
    additionalProperties: false
    default: {}
    properties:
      dpi: {type: integer, minimum: 30, maximum: 1200, default: 150}
      c1_close_frac:
        type: number
        exclusiveMinimum: 0
        default: 0.2
        description: claim C1 in summary.md - the combined policy is "close" to a specialist if its RMS is at most this fraction above
