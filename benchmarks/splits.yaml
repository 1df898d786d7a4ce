# The leaderboard's protocol (issue 22): every controller is tuned on the tuning split only and ranked on
# the test split, whose worlds no controller was tuned on. `cfpc-bench tune` evaluates on `tuning`;
# `cfpc-bench leaderboard` runs `test` and refuses a controller whose tuning record saw a test scenario.
#
# A test entry is a built-in scenario name (or a YAML path), or {name, scenario, set} to run a variant
# of one with dotted-path overrides (here: the plane the built-ins were tuned on, made softer and moved,
# so that the plane kind is tested in the idealised world on a part nobody tuned on; and the two parts
# from files in a real UR5e's world). A `set` value replaces the whole field it names.
tuning:
  scenarios: [plane]
  seeds: [100, 101, 102]
  profile: constant
  duration: 6.0          # s: through contact, dwell and into the traverse (enough for the verdicts)
test:
  profile: constant
  seeds: [0, 1, 2]
  worlds:
    idealised:
      - {name: plane-moved, scenario: plane, set: {surface.k_e: 8000.0, surface.offset: -0.006}}
      - slope
      - curved
      - stepped
      - complex
      - casting
      - blade
    ur5e:
      - plane-ur5e
      - slope-ur5e
      - curved-ur5e
      - stepped-ur5e
      - complex-ur5e
      # the two parts from files in the same world (as the -ur5e scenarios are made: the robot and sensor
      # sections replaced by the UR5e profiles)
      - {name: casting-ur5e, scenario: casting, set: {robot: {profile: ur5e}, sensor: {profile: ur-e-builtin}}}
      - {name: blade-ur5e, scenario: blade, set: {robot: {profile: ur5e}, sensor: {profile: ur-e-builtin}}}
