# The docs/YOUR_CYLINDER.md example: a Festo DSNU-25-200-style cylinder (bore 25 mm, rod 10 mm,
# stroke 200 mm, 1.0 kg moving, 6 bar gauge, LASHIP-style valves), its rig file written by
#   pneumatic-rig rig new config/examples/dsnu_25_200.yaml --like laship --bore 0.025 \
#     --rod 0.010 --stroke 0.200 --mass 1.0 --supply-gauge 6.0e5
# A 20 mm extension step from mid-stroke. No paper: this is not a paper rig.
scenario:
  description: DSNU-25-200 example (docs/YOUR_CYLINDER.md), position step of 20 mm from mid-stroke
  rig: ../examples/dsnu_25_200.yaml   # relative to this file (else a name in config/)
  duration_s: 5.0                # the step at 1 s, ~1 s of travel at the ~25 mm/s the flow-control valves allow, 3 s to settle
  mode: position
  reference:
    kind: step
    initial_value: 0.100         # the rig's initial.position_m: mid-stroke, at rest (initial.equilibrium)
    final_value: 0.120           # 20 mm towards the rod end (x > 0 extends: rod_side b)
    step_time_s: 1.0             # 1 s at rest first, to show the start at rest
