"""The FastAPI backend of the annotation game and the REST ``/identify`` endpoint."""
