# Deixis: the game backend, the /identify API and the live demo in one image.
FROM python:3.11-slim-bookworm
ENV PYTHONDONTWRITEBYTECODE=1 PYTHONUNBUFFERED=1 PIP_NO_CACHE_DIR=1 DEIXIS_DATA_DIR=/data
# The system libraries scripts/install-system-deps.sh installs for `make run`:
# liblapack3 (`robotic`, KOMO and the PR2 model, links against it); curl for the healthchecks.
RUN apt-get update \
 && apt-get install -y --no-install-recommends liblapack3 curl \
 && rm -rf /var/lib/apt/lists/*
WORKDIR /app
COPY pyproject.toml README.md ./
COPY backend ./backend
COPY annotation_db ./annotation_db
COPY sim ./sim
COPY frontend ./frontend
# Editable: the pages are served from frontend/ next to the backend package's source tree.
RUN pip install -e .
VOLUME /data
EXPOSE 8000 8080
CMD ["deixis", "serve", "--host", "0.0.0.0", "--port", "8000"]
