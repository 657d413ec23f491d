"""REST API and dashboard over the supervisor snapshot."""
