# The learned-compensation study: the hypotheses about why the experiment policy loses to open loop on
# the lab twin, each run as an overlay over config/quick.yaml (own outdir, seeds 0-4), with the
# prediction written before its run. `cdprl study` reads each run's lab table (test line) and states
# whether the measured DRL / open-loop end-point ratio fell inside the predicted interval.
# Predictions are written from the diagnosis of the quick run (3 seeds: DRL 20.2 mm, open loop 15.4,
# calibrated 0.86; the policy compensates in the wrong direction; beta 20 once gave 13.4) and from the
# mechanism each hypothesis names; they are not edited after the run.
base: config/quick.yaml
rows:
  - id: H0
    overlay: config/ablations/h0_baseline.yaml
    change: quick profile unchanged (policy without the action to be performed; critics see all 30 values)
    prediction: >-
      as the 3-seed run: worse than open loop, the policy clones the episodes' m
    end_ratio: [1.1, 1.6]
  - id: H1a
    overlay: config/ablations/h1_critics_blind.yaml
    change: critics without the encoders and the action to be performed (they cannot read m); policy as H0
    prediction: >-
      the advantages now rank the episodes by their m, but the policy still reads m from the encoders
      and clones each episode at its own states: at most a partial gain
    end_ratio: [0.6, 1.3]
  - id: H1b
    overlay: config/designs/reference_velocity.yaml
    change: >-
      policy and critics see only the reference at completion and the cable velocities (enc_delta);
      neither can read m
    prediction: >-
      every state holds the whole range of m, the advantage picks the best-compensating m, and the policy
      moves to it: at most half of open loop's end-point error
    end_ratio: [0.0, 0.5]
  - id: H1c
    overlay: config/ablations/h1_actor_blind.yaml
    change: policy sees only the reference and the cable velocities; critics see all 30 values (as H0)
    prediction: >-
      the critics read m, advantages ~ 0, the weights ~ 1: the blind policy clones the average behaviour
      (m ~ 0), i.e. about open loop
    end_ratio: [0.85, 1.15]
  - id: H6-xyz
    overlay: config/designs/cartesian_velocity.yaml
    change: >-
      as H1b, but the policy reads the commanded displacement in Cartesian coordinates (xyz_delta, 3
      values) instead of the cable velocities; critics read it and the reference at completion
    prediction: >-
      written after H1b (advantages ranked the episodes, corr(A, return) +0.55, but the policy's x went to
      -20 mm, the wrong sign): the wrong direction is the cable-space input extrapolated to the test
      line's direction of motion; in Cartesian coordinates eq. (15)'s act_j = m_j dx_j is a function of
      the input, so the policy reaches the advantage-weighted m: at most half of open loop's end error
    end_ratio: [0.0, 0.5]
  - id: H6-dirs
    overlay: config/designs/cartesian_velocity_dirs.yaml
    change: >-
      as H6-xyz over behaviour data on 15 two-part paths of drawn directions (2 episodes each, the same
      30 episodes) instead of the paper's 5 paths
    prediction: >-
      written after H6-xyz (the test line's inputs lie ~30x the data's spacing away from every dataset
      state, and the policy extrapolates x to -0.10 mm per cycle where the nearest data ask +0.003):
      data that cover the directions of motion leave nothing to extrapolate; at most half of open loop
    end_ratio: [0.0, 0.5]
  - id: H2-walk
    overlay: config/ablations/h2_walk.yaml
    change: eq. (15) with m as a random walk within the episode (step 0.1 x half-width per cycle)
    prediction: >-
      states now hold several actions, so the critics can rank them; the policy still sees the encoders
      and part of the gain is lost to cloning: better than H0, not half of open loop
    end_ratio: [0.5, 1.1]
  - id: H2-N1
    overlay: config/ablations/h2_redraw1.yaml
    change: eq. (15) with m redrawn every action cycle
    prediction: >-
      the cumulative compensation averages out (it spreads as sqrt of the cycles), the data hardly
      contain the compensated states: about open loop
    end_ratio: [0.8, 1.2]
  - id: H2-N5
    overlay: config/ablations/h2_redraw5.yaml
    change: eq. (15) with m redrawn every 5 action cycles (0.2 s)
    prediction: between N1 and N25
    end_ratio: [0.6, 1.2]
  - id: H2-N25
    overlay: config/ablations/h2_redraw25.yaml
    change: eq. (15) with m redrawn every 25 action cycles (1 s)
    prediction: as the random walk
    end_ratio: [0.5, 1.2]
  - id: H3-IQL
    overlay: config/ablations/h3_d3rlpy_iql.yaml
    change: the same data through d3rlpy's IQL
    prediction: "the failure is the data's, not this IQL's: as H0"
    end_ratio: [1.0, 1.7]
  - id: H3-TD3BC
    overlay: config/ablations/h3_d3rlpy_td3bc.yaml
    change: the same data through d3rlpy's TD3+BC
    prediction: >-
      it maximises Q over actions, so it can leave the data's actions, but Q reads m like IQL's: no better
      than open loop
    end_ratio: [0.8, 1.8]
  - id: H3-CQL
    overlay: config/ablations/h3_d3rlpy_cql.yaml
    change: the same data through d3rlpy's CQL
    prediction: as TD3+BC
    end_ratio: [0.8, 1.8]
  - id: H4-beta20
    overlay: config/ablations/h4_beta20.yaml
    change: beta 20
    prediction: sharper weights help a little (one seed gave 13.4 mm), still no halving
    end_ratio: [0.7, 1.2]
  - id: H4-beta1
    overlay: config/ablations/h4_beta1.yaml
    change: beta 1
    prediction: "closer to behaviour cloning: worse than H0 or as H0"
    end_ratio: [1.1, 1.7]
  - id: H4-tau0.95
    overlay: config/ablations/h4_expectile095.yaml
    change: expectile 0.95
    prediction: "V nearer the best action, but the advantages stay ~ 0 within a state: as H0"
    end_ratio: [0.9, 1.6]
  - id: H4-tau0.7
    overlay: config/ablations/h4_expectile07.yaml
    change: expectile 0.7
    prediction: as H0
    end_ratio: [1.0, 1.6]
  - id: H4-gamma0.9
    overlay: config/ablations/h4_discount09.yaml
    change: discount 0.9
    prediction: "a shorter horizon does not give the critics m-free states: as H0"
    end_ratio: [0.9, 1.6]
  - id: H5-250ep
    overlay: config/ablations/h5_250episodes.yaml
    change: 250 recorded episodes (the paper's count) instead of 30, same steps
    prediction: >-
      more episodes of the same per-episode exploration add no within-state contrast (the paper-scale
      single seed ended at 26.9 mm): as H0 or worse
    end_ratio: [1.0, 1.9]
  - id: H7
    overlay: config/designs/gain_velocity.yaml
    change: >-
      gain head: the policy's mean is a per-axis gain (|g| <= 0.05, a function of the reference position
      at completion) times the commanded displacement xyz_delta; critics read that position and
      xyz_delta (as H6-xyz)
    prediction: >-
      written after H6-dirs: the compensation is zero at rest and linear in the motion, so nothing
      integrates a per-cycle bias and an unseen direction of motion needs no extrapolation; the critics
      rank the episodes' m (H1b/H6-xyz diagnosis), and beta 5 moves the weighted m only part of the way
      from the behaviour's mean (0) towards m*: the calibrated sign on every axis, 0.3-0.8 of open loop
    end_ratio: [0.3, 0.8]
  - id: H7-ctrl
    overlay: config/ablations/h7_gain_critics_all.yaml
    change: as H7, but the critics see the whole 30-value state (as H0)
    prediction: >-
      the critics read m again (advantages ~ 0), so the gain is the behaviour's average m (~ 0): about
      open loop, no longer worse than it (the gain head removes the drift, not the missing signal)
    end_ratio: [0.85, 1.15]
  - id: H7-beta20
    overlay: config/ablations/h7_gain_beta20.yaml
    change: as H7 with beta 20
    prediction: >-
      sharper weights move the gain further towards m*: below H7, 0.15-0.6 of open loop
    end_ratio: [0.15, 0.6]
  - id: H7-beta50
    overlay: config/ablations/h7_gain_beta50.yaml
    change: as H7 with beta 50 (weights at the clip for A > 0.09)
    prediction: >-
      written after H7 (0.80), H7-ctrl (0.95) and H7-beta20 (0.45): with critics blind to m, A is the
      one-step reward difference (std 0.15 = 0.04 x ~4 mm), so beta sets how sharply AWR selects the
      better-compensating m (e-fold per 0.05 A at beta 20, per 0.02 at beta 50); the clip flattens the
      top, fewer transitions carry the fit: about H7-beta20, with a wider spread over seeds
    end_ratio: [0.25, 0.55]
  - id: H7-250ep-beta20
    overlay: config/ablations/h7_gain_250ep_beta20.yaml
    change: as H7-beta20 on 250 recorded episodes (the paper's count) instead of 30
    prediction: >-
      written after H7-beta20: 50 instead of 6 draws of m per path put draws nearer m* at every state and
      average the weighted m over more episodes: below H7-beta20 with a narrower spread
    end_ratio: [0.2, 0.45]
  - id: H8
    overlay: config/designs/gain_affine.yaml
    change: >-
      as H7-beta20 with a gain affine in the reference position (actor_hidden [], 12 parameters)
      instead of a 2 x 256 gain network
    prediction: >-
      written after H7-beta20's held-out run (test line 0.45, held-out lab lines 0.97, 3 of 8 lines worse
      than open loop): the 2 x 256 gain is arbitrary away from the training paths; the eq. (15) gap is
      close to linear (the constant calibrated m* gets 0.85 mm), so an affine gain loses nothing on the
      test line and cannot bend on the held-out lines: test line 0.3-0.6, held-out lab mean 0.4-0.7
    end_ratio: [0.3, 0.6]
  - id: H8-beta50
    overlay: config/ablations/h8_affine_beta50.yaml
    change: as H8 with beta 50
    prediction: >-
      written after H8 (0.54, +- 0.03 over seeds) and H7-beta50 (0.39): beta 50 moved the 2 x 256 gain
      from 0.45 to 0.39 of open loop; the affine gain moves the same way, with its narrow spread:
      0.3-0.5 on the test line, the held-out lab lines as H8's
    end_ratio: [0.3, 0.5]
  - id: H9
    overlay: config/designs/gain_constant.yaml
    change: >-
      the gain head without state input (a constant per-axis gain, 3 parameters), beta 50, critics blind
      to m (as H7/H8)
    prediction: >-
      written after H8's held-out run (test line 0.54, held-out lab 0.68, one line 1.16) and before H8-beta50's
      result: a constant gain cannot extrapolate with position, so every held-out line gets the same
      fraction of the calibrated compensation as the test line; beta 50 as in H7-beta50 (0.39): test line
      0.3-0.5, held-out lab mean at most 0.6
    end_ratio: [0.3, 0.5]
  - id: H10
    overlay: config/ablations/h10_gain_constant_lr3e-3.yaml
    change: as H9 with a 10x policy learning rate (3e-3) for the 3-parameter gain
    prediction: >-
      written after diagnosing H9 (seed 0): AWR's fixed point of the constant gain is 0.49 / 0.56 / 0.80 of
      m* (x / y / z), the trained policy 0.33 / 0.54 / 0.82, so x stops short; a faster policy step reaches
      the fixed point in x (0.45-0.5 of m*) and leaves y and z: end residual about (0.51, 0.44, 0.20) x open
      loop's per axis, test line 0.36-0.43; held-out lab mean 0.45-0.52
    end_ratio: [0.36, 0.43]
  - id: H11
    overlay: config/ablations/h11_gain_constant_ddpg_bc.yaml
    change: >-
      as H9 with the policy extracted by DDPG+BC (maximise the critics' Q, scaled by the mean |advantage|,
      with a behaviour-cloning weight 0.4) instead of AWR; same critics, data and steps
    prediction: >-
      written before any H11 run (round two of the study, after H9/H10: AWR's fixed point 0.27-0.82 of m*
      per axis). The behaviour's actions are small in bound units (m in +-0.02 on ~1 mm per cycle: ~0.05
      of the 0.3 mm bound), so with the Q term scaled by E|A| the behaviour-cloning pull (weight 0.4) is
      ~1/400 of the pull towards the critics' argmax: the gain goes to where the critics put the best
      compensation, 0.8-1.1 of m* on every axis, if their action gradient is right, which the H9
      diagnosis (advantages ranked the episodes' m) suggests. Test line 0.05-0.25 of open loop (the
      calibrated controller 0.055); held-out lab mean 0.1-0.35
    end_ratio: [0.05, 0.25]
# The simulation half (claim C1 with the paper's policy input, the whole 30-value state): does H1 or H2
# explain that failure and fix it? Each row is a simulation-only overlay over the quick profile (5
# seeds); `cdprl study` reads its tables/sim/results_table.csv and states the linear policy's path RMS
# on the linear validation lines / open loop's (rms_ratio, predicted interval) and C1's verdict.
# Predictions written before the runs, from the 3-seed run of ablation paper_actor_state (linear policy
# 8.75 +- 4.8 mm against open loop 6.93, ratio 1.26; circular 15.7 +- 32 against 8.09) and from the
# filtered behaviour cloning of the linear data (with the action columns 27-29 the clone fits the data
# almost exactly, MSE 3.7e-6, and is worse than open loop on 8 of 10 lines in closed loop; without them
# it beats open loop on all 10): the failure is the policy's own output returning through its input.
sim_rows:
  - id: S0
    overlay: config/ablations/sim_h0_paper_actor.yaml
    change: the paper's policy input (all 30 values); critics see all 30 values; quick profile otherwise
    prediction: >-
      as the 3-seed run: the linear policy no better than open loop on the linear lines, C1 not
      reproduced
    rms_ratio: [0.9, 2.0]
  - id: S1
    overlay: config/ablations/sim_h1_paper_actor.yaml
    change: as S0 with critics blind to the encoders and the action to be performed (H1)
    prediction: >-
      the critics were not the failure in simulation (the quick profile's policy wins with critics that
      see everything); the policy still feeds its own output back through columns 27-29: as S0, C1 not
      reproduced. H1 does not explain the simulation failure
    rms_ratio: [0.9, 2.0]
  - id: S2
    overlay: config/ablations/sim_h2_paper_actor.yaml
    change: as S0 over data whose eq. (14) m follows a random walk within the episode (H2)
    prediction: >-
      the previous action still predicts the next one (the walk's step is 0.1 x the half-width per cycle),
      so the clone still fits through columns 27-29 and the feedback stays: at best a little better than
      S0, C1 not reproduced. H2 does not explain it either
    rms_ratio: [0.8, 1.8]
