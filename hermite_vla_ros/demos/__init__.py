"""Scripted demonstrations: the scripted expert (a policy) and the rollout that records episodes."""
