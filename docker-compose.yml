# A team deployment: PostgreSQL, one API process, and any number of workers sharing the
# database's durable queues:   docker compose up -d --scale worker=4
name: mpctune

x-app-env: &app-env
  MPCTUNE_DATABASE_URL: postgresql+psycopg://mpctune:mpctune@db:5432/mpctune
  MPCTUNE_CACHE_DIR: /home/mpctune/.cache/mpctune

services:
  db:
    image: postgres:16
    environment:
      POSTGRES_USER: mpctune
      POSTGRES_PASSWORD: mpctune
      POSTGRES_DB: mpctune
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U mpctune -d mpctune"]
      interval: 5s
      timeout: 5s
      retries: 10
    restart: unless-stopped

  api:
    build: .
    image: mpctune:latest
    # Applies the migrations on start, then serves the REST API and the browser app.
    command: ["mpctune", "serve", "--no-worker", "--host", "0.0.0.0", "--port", "8000"]
    environment: *app-env
    ports:
      - "8000:8000"
    depends_on:
      db:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health', timeout=4)"]
      interval: 15s
      timeout: 5s
      retries: 3
      start_period: 30s
    restart: unless-stopped

  worker:
    build: .
    image: mpctune:latest
    # Same image; scale with --scale worker=N (no fixed name or port, so replicas can coexist).
    command: ["mpctune", "worker"]
    environment: *app-env
    depends_on:
      db:
        condition: service_healthy
      api:
        condition: service_healthy
    healthcheck:
      # The worker can reach the shared database (its queues live there).
      test: ["CMD", "python", "-c", "from mpctune.settings import get_settings; from mpctune.store import open_store; open_store(get_settings().database_url).close()"]
      interval: 30s
      timeout: 10s
      retries: 3
    restart: unless-stopped

volumes:
  pgdata:
