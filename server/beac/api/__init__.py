"""The console server: FastAPI routes over the engine (which never imports this)."""
