"""`app.py retrieve "TEXT"`: one retrieval, printed as one JSON object on stdout.

    {"impedance": {"id", "label", "score", "K", "D"},
     "gripper": {"id", "label", "score", "angle"},
     "abstained", "margin", "latency_ms"}

K, D and angle are per arm ({"left": ..., "right": ...}) and are exactly what the
controller would receive: an arm the task does not use, or every arm when retrieval
abstains, carries the safe fallback (most compliant validated gains, gripper open). When
abstained, the ids and labels are null and the scores are those of the nearest entries;
the reason is logged on stderr. `latency_ms` is embedding + search of both stages (the
model load is not included).
"""
from __future__ import annotations

import argparse
import sys

from common.jsonio import dumps
from rag.index import INDEX_KINDS

MODE_CHOICES = {"two-stage": "two_stage", "one-stage": "one_stage"}


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "retrieve", help="look up impedance gains and a gripper angle for a task label",
        description=__doc__.splitlines()[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("text", help='the task label, e.g. "wipe the table with a sponge"')
    p.add_argument("--mode", choices=sorted(MODE_CHOICES), default="two-stage",
                   help="two-stage (label -> impedance, label + description -> gripper) or one-stage ablation")
    p.add_argument("--index", choices=INDEX_KINDS, default="flat", help="FAISS index type (default: exact)")
    p.add_argument("--impedance-db", metavar="PATH", help="impedance database (default databases/impedance.json)")
    p.add_argument("--gripper-db", metavar="PATH", help="gripper database (default databases/gripper.json)")
    p.set_defaults(func=handle)


def handle(args) -> int:
    # Imports here: `app.py --help` must not load torch.
    from rag.abstention import MODES
    from rag.index import IndexConfig
    from rag.retrieval import Retriever, clean_query, default_retriever, result_json
    from rag.schema import GRIPPER_PATH, IMPEDANCE_PATH, load_gripper, load_impedance

    assert set(MODE_CHOICES.values()) == set(MODES)
    clean_query(args.text)  # refuse an empty or oversized query before loading the model
    if args.impedance_db or args.gripper_db:
        retriever = Retriever(impedance=load_impedance(args.impedance_db or IMPEDANCE_PATH),
                              gripper=load_gripper(args.gripper_db or GRIPPER_PATH),
                              index_config=IndexConfig(kind=args.index))
    else:
        retriever = default_retriever(args.index)
    result = retriever.retrieve(args.text, mode=MODE_CHOICES[args.mode])
    sys.stdout.write(dumps(result_json(retriever, result)) + "\n")
    return 0
