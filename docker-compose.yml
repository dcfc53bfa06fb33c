# The store on PostgreSQL: a primary, a streaming replica of it, a one-shot migration, then two
# API processes. Both write to the primary and read priors, snapshots and history from the
# replica (READ_DATABASE_URL); a read that must see a newer version than the replica has
# replayed (min_version, as_of) goes to the primary, and so does every read while it is down.
x-api: &api
  build: .
  command: ["priorstore", "serve", "--host", "0.0.0.0", "--port", "8000", "--workers", "2", "--require-auth"]
  environment:
    DATABASE_URL: postgresql+psycopg://priorstore:priorstore@db:5432/priorstore
    READ_DATABASE_URL: postgresql+psycopg://priorstore:priorstore@db-replica:5432/priorstore
  depends_on:
    migrate:
      condition: service_completed_successfully
  healthcheck:
    test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/readyz')"]
    interval: 5s
    timeout: 3s
    retries: 10

services:
  db:
    image: postgres:16
    # The WAL a streaming replica replays (PostgreSQL 16's defaults, said out loud).
    command: ["postgres", "-c", "wal_level=replica", "-c", "max_wal_senders=10"]
    environment:
      POSTGRES_USER: priorstore
      POSTGRES_PASSWORD: priorstore
      POSTGRES_DB: priorstore
    configs:
      - source: replication-role
        target: /docker-entrypoint-initdb.d/replication.sh
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      # Over TCP: the entrypoint's first, socket-only server is not the one replicas copy.
      test: ["CMD-SHELL", "pg_isready -h 127.0.0.1 -U priorstore -d priorstore"]
      interval: 2s
      timeout: 3s
      retries: 30

  db-replica:
    image: postgres:16
    user: postgres
    # On first start, a base backup of the primary with its standby settings (-R); then a hot
    # standby that replays the primary's WAL as it streams.
    entrypoint: ["bash", "-c"]
    command:
      - |
        if [ ! -s "$$PGDATA/PG_VERSION" ]; then
          pg_basebackup -h db -U replicator -D "$$PGDATA" -R -X stream -c fast
          chmod 700 "$$PGDATA"
        fi
        exec postgres -c hot_standby=on
    environment:
      PGPASSWORD: replicator
    volumes:
      - pgreplica:/var/lib/postgresql/data
    depends_on:
      db:
        condition: service_healthy
    restart: on-failure
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -h 127.0.0.1 -U priorstore -d priorstore"]
      interval: 2s
      timeout: 3s
      retries: 30

  migrate:
    build: .
    command: ["priorstore", "migrate"]
    environment:
      DATABASE_URL: postgresql+psycopg://priorstore:priorstore@db:5432/priorstore
    depends_on:
      db:
        condition: service_healthy
    restart: "no"

  api:
    <<: *api
    ports:
      - "8000:8000"

  api-2:
    <<: *api
    ports:
      - "8001:8000"

configs:
  # The role the replica's base backup and WAL stream log in as, and the line that lets it.
  replication-role:
    content: |
      set -e
      psql -v ON_ERROR_STOP=1 -U "$$POSTGRES_USER" -d "$$POSTGRES_DB" \
        -c "CREATE ROLE replicator WITH REPLICATION LOGIN PASSWORD 'replicator'"
      echo "host replication replicator all scram-sha-256" >> "$$PGDATA/pg_hba.conf"

volumes:
  pgdata:
  pgreplica:
