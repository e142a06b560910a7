# The G1 tabletop question tree: the paper's "structured visual reasoning through
# sequential yes/no queries" (HumanoidVLM, seed 000, section 2) as data.
#
# Walking starts at `root`. Every node asks one yes/no question about the head-camera
# image; its `if_yes` / `if_no` names the next node or a leaf. A leaf is one of `labels` (a task
# label, exactly the impedance database's label) or `unknown` (none of the known tasks:
# the classifier reports an empty label with confidence 0, and retrieval uses its safe
# fallback). The trace keeps (question, answer, probability of that answer) per step.
#
# Confidence of a result = the product of the probabilities of the answers taken along
# the path (the probability of the whole path under the model's answers).
#
# `yes_for` lists the scenes (scenarios/g1/NAME.yaml) whose image answers the question
# "yes"; every other scene and `none` (a table with no known task) answer "no". These are
# the ground-truth answers of the training data and the evaluation, never an input to
# the classifier.

root: q_task
unknown: unknown

labels:
  follow_surface: follow an irregular surface with the right hand
  apply_pressure: apply pressure with the massage ball
  dual_placement: bimanual placement of an egg and a sauce bottle
  tool_interaction: poke the food with a fork
  grasp_lift: grasp the wooden block from the table and lift it
  wipe_table: wipe the table with a sponge
  lift_paper_cup: lift the paper cup with the left hand
  pick_tomato: pick up the ripe tomato
  lift_plush_toy: lift the plush toy with the left hand

nodes:
  q_task:
    question: Is there an object to manipulate or a surface to work on, on the table or in a hand?
    yes_for: [follow_surface, apply_pressure, dual_placement, tool_interaction, grasp_lift, wipe_table,
              lift_paper_cup, pick_tomato, lift_plush_toy]
    if_yes: q_tool
    if_no: unknown
  q_tool:
    question: Is the right hand holding a tool?
    yes_for: [tool_interaction, wipe_table]
    if_yes: q_fork
    if_no: q_two
  q_fork:
    question: Is the tool a fork, above a piece of food?
    yes_for: [tool_interaction]
    if_yes: tool_interaction
    if_no: q_sponge
  q_sponge:
    question: Is the tool a sponge, above a spill on the table?
    yes_for: [wipe_table]
    if_yes: wipe_table
    if_no: unknown
  q_two:
    question: Are there two objects to place, an egg and a sauce bottle, with two plates?
    yes_for: [dual_placement]
    if_yes: dual_placement
    if_no: q_surface
  q_surface:
    question: Is there a surface to work on, a bumpy board or an exercise mat?
    yes_for: [follow_surface, apply_pressure]
    if_yes: q_board
    if_no: q_left
  q_board:
    question: Is there a bumpy green board to follow?
    yes_for: [follow_surface]
    if_yes: follow_surface
    if_no: q_ball
  q_ball:
    question: Is there a massage ball on an exercise mat?
    yes_for: [apply_pressure]
    if_yes: apply_pressure
    if_no: unknown
  q_left:
    question: Is the object to lift on the left side of the table, for the left hand?
    yes_for: [lift_paper_cup, lift_plush_toy]
    if_yes: q_cup
    if_no: q_tomato
  q_cup:
    question: Is it a paper cup?
    yes_for: [lift_paper_cup]
    if_yes: lift_paper_cup
    if_no: q_plush
  q_plush:
    question: Is it a plush toy?
    yes_for: [lift_plush_toy]
    if_yes: lift_plush_toy
    if_no: unknown
  q_tomato:
    question: Is there a ripe tomato to pick up?
    yes_for: [pick_tomato]
    if_yes: pick_tomato
    if_no: q_block
  q_block:
    question: Is there a wooden block to grasp and lift?
    yes_for: [grasp_lift]
    if_yes: grasp_lift
    if_no: unknown
