"""Hardware stage adapters: TwinCAT 3 (ADS, Scope View CSV) and Vicon (Nexus CSV, C3D, DataStream).

Modules (one concern each):

* ``interfaces`` — typed records (``PlcSample``, ``MocapFrame``, ``PlcLog``, ``MocapLog``) and protocols
  (``PlcLink``, ``MocapSource``, ``LogSource``, ``PlantStepper``, ``Clock``).
* ``symbols`` — the PLC symbol contract (GVL names, types, units) shared by the live link, the emulated PLC
  and the Scope-log channel convention.
* ``tc3scope``, ``nexus``, ``c3d`` — log file formats (read and write).
* ``match`` — the paper's timeline matching (§4.2) plus rotation and drift extensions.
* ``ads_link`` — ``AdsPlcLink`` (pyads, one sum read + one sum write per action cycle).
* ``emulated_plc`` — ``EmulatedPlc``: a plant behind a 2 ms PLC task served over real ADS on loopback.
* ``mocap`` — ``MocapRecorder`` (emulated 100 Hz Vicon) and ``ViconDssdkSource`` (live DataStream SDK).
* ``safety`` — allow-list, compensation clipping, deadline hold; ``live`` — the 40 ms ``LiveLoop``.
* ``replay`` — logs from files behind the same interfaces.

Units are SI inside (m, s, N, rad); non-SI values carry the unit in their name (``t_ms``, ``cost_mm``).
"""
