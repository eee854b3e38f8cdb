# Deixis deployment: PostgreSQL, two backend replicas, and the live 3D demo.
#   export DEIXIS_ADMIN_TOKEN=$(openssl rand -hex 32)   # one admin token for every replica
#   docker compose up --build
# Ports on the host: 8000-8001 (the two backend replicas: game, admin, /identify, /docs),
# 8080 (the live 3D demo). The database is reachable only inside the compose network.
# More replicas: docker compose up --scale backend=3 (widen the host port range to 8000-8002).
# Documented in docs/deploy.md; checked by tests/deploy/test_compose.py.
name: deixis

x-deixis-env: &deixis-env
  DEIXIS_DATABASE_URL: postgresql+psycopg://deixis:${DEIXIS_DB_PASSWORD:-deixis}@db:5432/deixis
  DEIXIS_ADMIN_TOKEN: ${DEIXIS_ADMIN_TOKEN:?set DEIXIS_ADMIN_TOKEN (e.g. openssl rand -hex 32)}
  DEIXIS_DATA_DIR: /data

services:
  db:
    image: postgres:16-bookworm
    environment:
      POSTGRES_USER: deixis
      POSTGRES_PASSWORD: ${DEIXIS_DB_PASSWORD:-deixis}
      POSTGRES_DB: deixis
    volumes:
      - db-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U deixis -d deixis"]
      interval: 5s
      timeout: 3s
      retries: 20
    restart: unless-stopped

  backend:
    build: .
    # The demo runs as its own service, so each replica serves only the game and the API.
    command: ["deixis", "serve", "--host", "0.0.0.0", "--port", "8000", "--no-demo"]
    environment:
      <<: *deixis-env
    ports:
      - "8000-8001:8000"
    deploy:
      replicas: 2
    depends_on:
      db:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8000/health"]
      interval: 10s
      timeout: 3s
      retries: 30
      # The first start seeds the database from the 22 simulated paper environments and
      # trains the first model.
      start_period: 300s
    restart: unless-stopped

  demo:
    build: .
    command: ["deixis", "viewer", "--host", "0.0.0.0", "--port", "8080"]
    environment:
      <<: *deixis-env
    ports:
      - "8080:8080"
    depends_on:
      backend:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8080/"]
      interval: 10s
      timeout: 3s
      retries: 30
      start_period: 60s
    restart: unless-stopped

volumes:
  db-data:
