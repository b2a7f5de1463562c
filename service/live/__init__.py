"""Live missions: a vehicle followed in flight, its mission re-planned and spliced as it flies."""
