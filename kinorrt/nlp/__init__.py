"""Nonlinear steering as CasADi/ipopt NLPs (`solver`), their independent verification
(`verify`), and the direct transcription that refines a solution within its route (`refine`)."""
