# The Fetch home task: "Move {object} from the {receptacle} to the {goal}" in a generated
# home (seed), solved by the agent through OWMM-Agent JSON actions. Fields: FetchScenario in
# scenarios/fetch/schema.py (every field documented there).
description: "Fetch in a generated home moves an object between receptacles (OWMM-Agent actions)"
seed: 900000          # test split (seeds 900000..); override with --seed
agent: embedded       # the network trained here (models/fetch/owmm_embedded.safetensors); expert: the scripted expert reading the ground truth
max_steps: 20         # decision budget
max_sim_time: 400.0   # [s]
plant:
  time_step: 0.006666666666666667   # SAP discrete step [s]: 1/150 s (README: Fetch speed)
camera:
  width: 640
  height: 480
  focal: !FovDegrees
    y: 50.0
