"""Benchmarks: campaigns in OMPL's database schema (`campaign`, `run`, `executors`,
`ompl_db`, `report`), OMPL peers (`ompl_peer`) and micro-benchmarks (`steer`, `planner`,
`geometry`, `nlp`, `refine`)."""
