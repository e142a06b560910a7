# A short, cheap smoke run: the one-room skill-test scene (a table and a shelf, one mug),
# a small camera. The embedded agent (or, with --agent expert, the scripted expert) moves the mug
# from the table to the shelf.
description: "One room, mug from the table to the shelf, small camera (fast smoke test)"
layout: single_table
agent: embedded       # the trained network; `--agent expert` for the scripted expert
max_steps: 12
max_sim_time: 150.0
camera:
  width: 320
  height: 240
  focal: !FovDegrees
    y: 50.0
