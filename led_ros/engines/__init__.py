"""Engines over the world definitions: a compiled batched one for training, pymunk for the sim node."""
