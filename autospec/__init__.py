"""AutoSpec."""
