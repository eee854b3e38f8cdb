# Deixis deployment: PostgreSQL, two backend replicas, and the live 3D demo.
#   docker compose up --build
# Ports on the host: 8000-8001 (the two backend replicas: game, /identify, /docs), 8080 (demo).
name: deixis

x-backend-env: &backend-env
  DEIXIS_DATABASE_URL: postgresql+psycopg://deixis:deixis@db:5432/deixis
  DEIXIS_DATA_DIR: /data

services:
  db:
    image: postgres:16-bookworm
    environment:
      POSTGRES_USER: deixis
      POSTGRES_PASSWORD: deixis
      POSTGRES_DB: deixis
    volumes:
      - db-data:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U deixis -d deixis"]
      interval: 5s
      timeout: 3s
      retries: 20

  backend:
    build: .
    command: ["deixis", "serve", "--host", "0.0.0.0", "--port", "8000", "--no-demo"]
    environment:
      <<: *backend-env
    volumes:
      - backend-data:/data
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
      start_period: 120s

  demo:
    build: .
    command: ["deixis", "viewer", "--host", "0.0.0.0", "--port", "8080"]
    environment:
      <<: *backend-env
    volumes:
      - backend-data:/data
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

volumes:
  db-data:
  backend-data:
