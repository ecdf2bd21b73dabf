"""The service's routers, one per concern: health, model, predict."""
