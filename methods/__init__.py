"""Built-in method plugins (registered by explicit import)."""
