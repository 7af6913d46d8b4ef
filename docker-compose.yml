# PostgreSQL, the service (migrates on start) and N workers sharing one artifact volume.
# Scale workers with: docker compose up --scale worker=4
services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: beacon
      POSTGRES_PASSWORD: beacon
      POSTGRES_DB: beacon
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U beacon"]
      interval: 2s
      retries: 30

  service:
    build: .
    command: ["beacon-service", "serve"]
    environment:
      BEACON_DATABASE_URL: postgresql+psycopg://beacon:beacon@postgres:5432/beacon
      BEACON_ARTIFACT_DIR: /artifacts
      BEACON_HOST: 0.0.0.0
      BEACON_PORT: "8000"
      BEACON_TOKENS: '{"change-me-submit": ["submit"], "change-me-worker": ["worker"], "change-me-admin": ["admin"]}'
    ports:
      - "8000:8000"
    volumes:
      - artifacts:/artifacts
    depends_on:
      postgres:
        condition: service_healthy

  worker:
    build: .
    command: ["beacon-worker", "serve"]
    environment:
      BEACON_API: http://service:8000
      BEACON_TOKEN: change-me-worker
    depends_on:
      - service
    deploy:
      replicas: 2

volumes:
  pgdata:
  artifacts:
