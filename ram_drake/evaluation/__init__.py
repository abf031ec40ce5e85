"""The paper's evaluation: task-suite episodes, the benchmark and its ablations."""
