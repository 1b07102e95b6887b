# mpctune image: the API and the workers run from this one image (see docker-compose.yml).
FROM python:3.11-slim AS base

# CPU-only torch: the default PyPI wheel for Linux bundles CUDA (several GB).
ARG TORCH_VERSION=2.13.0
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    MPCTUNE_HOST=0.0.0.0 \
    MPCTUNE_PORT=8000 \
    MPCTUNE_CACHE_DIR=/home/mpctune/.cache/mpctune

RUN useradd --create-home --uid 10001 mpctune
WORKDIR /app

RUN pip install "torch==${TORCH_VERSION}" --index-url "${TORCH_INDEX_URL}"
COPY pyproject.toml README.md ./
COPY backend ./backend
COPY frontend ./frontend
RUN pip install ".[postgres]"

USER mpctune
WORKDIR /home/mpctune
EXPOSE 8000
HEALTHCHECK --interval=15s --timeout=5s --start-period=30s --retries=3 \
  CMD python -c "import urllib.request,sys; urllib.request.urlopen('http://127.0.0.1:8000/api/v1/health', timeout=4); sys.exit(0)" || exit 1
CMD ["mpctune", "serve", "--no-worker"]
