"""PrimA6D++ toolkit: the whole chain (datagen -> model -> slam -> evaluation) as one job."""
