"""The simulation task suite: objects, randomisation, success predicates and the benchmark."""
