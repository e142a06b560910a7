# A generated home from the test split with a smaller camera; pass --seed 900000..999999 to
# choose the home (homes and tasks are generated from the seed).
description: "Generated test-split home, 320x240 camera (choose the home with --seed)"
seed: 900003
agent: embedded       # the trained network; `--agent expert` for the scripted expert
max_steps: 20
max_sim_time: 400.0
camera:
  width: 320
  height: 240
  focal: !FovDegrees
    y: 50.0
