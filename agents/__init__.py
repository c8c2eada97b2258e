"""The vehicle controller: models, OCP, collision potential, offline design, agent loop."""
