"""ComplexPeg-Hole's clearance tiers (the paper's easy/medium/hard), in one place: the dataset draws
objects by them, the curriculum's buckets are them, the evaluation reports per tier. A module of its
own so that light code (the schema, the curriculum) need not import the dataset."""
TIERS = ("easy", "medium", "hard")
