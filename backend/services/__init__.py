"""Backend services: catalogue cache, model registry, retraining, task assignment, seeding."""
