"""Scenario files: declarative flight tests (the pair's options, a timeline of ground-station actions in simulated
time, disturbances, expectations judged on the true state), `hexlink scenario run`, and the shipped library in
``hexlink/data/scenarios`` (docs/testing.md)."""
