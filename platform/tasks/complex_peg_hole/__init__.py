"""ComplexPeg-Hole: the parametric generator, the dataset and the ComplexPegHole-v1 task."""
