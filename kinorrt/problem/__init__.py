"""Planning problems: TOML/YAML files and bundled names (`load`), their fields (`parse`),
Dynobench instances (`dynobench`); the bundled problem files are in `bundled/`."""
from kinorrt.problem.load import Problem, load_problem

__all__ = ["Problem", "load_problem"]
