"""The planners: one tree-growing loop (`core`) and its parts (ChooseParent and Rewire in
`connect`, goal edges in `goal`, the delayed update in `update`, exact and relaxed cost
tests in `exact` and `bound`, compiled loops in `kernels`, NLP edges in `nlp`)."""
from kinorrt.planners.core import Planner, make_planner

__all__ = ["Planner", "make_planner"]
