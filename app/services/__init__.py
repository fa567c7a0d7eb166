"""Long-lived parts of the web app: engine host task, recorder, event bus, audit."""
