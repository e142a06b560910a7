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
# `yes_if` says when the true answer is "yes", from the objects in the image: `any` (at least
# one of the kinds is visible) or `all` (every kind is visible). A kind is an object model's
# name (models/objects/KIND.sdf); `right_hand:KIND` is that object held in the right hand.
# Visible = enough pixels of it in the renderer's label image (vlm/g1/compose.py), so the
# ground truth follows what the camera sees, not the scene's name: the basket alone is not
# pick_tomato, a tomato without its basket still is. When several task objects are in view,
# the tree's order decides (e.g. the tomato is asked about before the wooden block). These
# answers are the ground truth of the training data and the evaluation, never an input to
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
    yes_if: {any: [wavy_board, massage_ball, egg, sauce_bottle, "right_hand:fork", "right_hand:sponge",
                   wooden_block, paper_cup, plush_toy, tomato]}
    if_yes: q_tool
    if_no: unknown
  q_tool:
    question: Is the right hand holding a tool?
    yes_if: {any: ["right_hand:fork", "right_hand:sponge"]}
    if_yes: q_fork
    if_no: q_two
  q_fork:
    question: Is the tool a fork, above a piece of food?
    yes_if: {all: ["right_hand:fork", cheese_block]}
    if_yes: tool_interaction
    if_no: q_sponge
  q_sponge:
    question: Is the tool a sponge, above a spill on the table?
    yes_if: {all: ["right_hand:sponge", spill]}
    if_yes: wipe_table
    if_no: unknown
  q_two:
    question: Are there both an egg and a sauce bottle to place?
    yes_if: {all: [egg, sauce_bottle]}
    if_yes: dual_placement
    if_no: q_surface
  q_surface:
    question: Is there a bumpy board to follow or a massage ball to press?
    yes_if: {any: [wavy_board, massage_ball]}
    if_yes: q_board
    if_no: q_left
  q_board:
    question: Is there a bumpy green board?
    yes_if: {any: [wavy_board]}
    if_yes: follow_surface
    if_no: q_ball
  q_ball:
    question: Is there a massage ball?
    yes_if: {any: [massage_ball]}
    if_yes: apply_pressure
    if_no: unknown
  q_left:
    question: Is there a paper cup or a plush toy to lift with the left hand?
    yes_if: {any: [paper_cup, plush_toy]}
    if_yes: q_cup
    if_no: q_tomato
  q_cup:
    question: Is there a paper cup?
    yes_if: {any: [paper_cup]}
    if_yes: lift_paper_cup
    if_no: q_plush
  q_plush:
    question: Is there a plush toy?
    yes_if: {any: [plush_toy]}
    if_yes: lift_plush_toy
    if_no: unknown
  q_tomato:
    question: Is there a ripe tomato?
    yes_if: {any: [tomato]}
    if_yes: pick_tomato
    if_no: q_block
  q_block:
    question: Is there a wooden block?
    yes_if: {any: [wooden_block]}
    if_yes: grasp_lift
    if_no: unknown
