# heightcut API + embedded worker. Build: docker build -t heightcut .
FROM python:3.11-slim

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    HEIGHTCUT_DATA_DIR=/data \
    HEIGHTCUT_HOST=0.0.0.0 \
    HEIGHTCUT_PORT=8000

# libspatialindex for rtree (ray queries), libgomp for numba/scipy threads
RUN apt-get update \
    && apt-get install -y --no-install-recommends libspatialindex-dev libgomp1 \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /app
COPY pyproject.toml README.md ./
COPY app ./app
COPY pipeline ./pipeline
COPY segment ./segment
COPY deform ./deform
COPY mold ./mold
RUN pip install --no-compile . \
    && useradd --create-home --uid 10001 heightcut \
    && mkdir -p /data && chown heightcut:heightcut /data

USER heightcut
VOLUME ["/data"]
EXPOSE 8000
HEALTHCHECK --interval=30s --timeout=5s --start-period=20s --retries=3 \
    CMD python -c "import urllib.request,sys; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=4).status == 200 else 1)"
CMD ["heightcut", "serve"]
