"""The experiment stage (paper §4): lab recordings through the PLC adapter, timeline matching, the
experiment dataset and the test-line evaluation.

* :mod:`cdprl.lab.session` — one episode of the emulated lab: the Exudyn plant behind the emulated
  TwinCAT task, served over loopback ADS, the 40 ms policy loop (§3.1-3.3) and the 100 Hz Vicon recorder,
  all on one virtual clock (deterministic);
* :mod:`cdprl.lab.recordings` — the per-episode files in the real layouts (TwinCAT Scope CSV, Vicon Nexus
  CSV, the policy-loop log) and the folder layout a lab drops its own logs into (``lab.replay_dir``);
* :mod:`cdprl.lab.build` — timeline matching (§4.2) and the experiment dataset (docs/design.md §4.2);
* :mod:`cdprl.lab.testline` — the test line (0,0,0) -> (0.5, 1, 1) m under open loop, open loop with the
  tension-distribution form and DRL, with the position estimates of Fig. 11.
"""
