# lpjax main configuration. Groups: scenario, controller (method), fidelity (preset of the
# flags where the paper and its released code differ), sensor (how robots see: exact, lidar,
# depth_camera). Every key can be overridden and swept from the command line: `python -m lpjax.sweep liveness.thresh=0.1,0.3,0.5`.
# Every key's type, range, default, unit and meaning is declared once, in lpjax/config/schema.py (the
# first default below; `python -m lpjax.sweep --help` lists them): this file sets only what differs
# from those defaults (nothing today), the presets in conf/<group>/ what their choice sets.
defaults:
  - lpjax_schema      # the schema: types, ranges and defaults of every key (lpjax/config/schema.py)
  - _self_            # first after it, so that a preset's values (e.g. fidelity=reference's liveness.zeta) win
  - scenario: doorway
  - controller: livepoint
  - fidelity: paper
  - sensor: exact
