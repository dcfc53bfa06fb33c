# The prior store's API image: `priorstore serve` on the DATABASE_URL it is given.
FROM python:3.11-slim
WORKDIR /app
COPY pyproject.toml README.md alembic.ini ./
COPY service ./service
COPY client ./client
COPY migrations ./migrations
RUN pip install --no-cache-dir '.[server]'
EXPOSE 8000
CMD ["priorstore", "serve", "--host", "0.0.0.0", "--port", "8000", "--require-auth"]
