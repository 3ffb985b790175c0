"""Training of the lifter, the pose-prior refiner fit and TorchScript export (not used by the node)."""
