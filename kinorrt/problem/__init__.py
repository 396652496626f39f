"""Planning problems: the validated `Goal` / `Problem` (`core`), TOML/YAML files and bundled
names (`load`), their fields (`parse`), Dynobench instances (`dynobench`); the bundled problem
files are in `bundled/`."""
from kinorrt.problem.core import Goal, Problem
from kinorrt.problem.load import load_problem

__all__ = ["Goal", "Problem", "load_problem"]
