# passivity-cbf web app: `scripts/setup.sh --serve-only` (the app without its tests or chromium), then
# `passivity-cbf serve` on all interfaces.
#   docker build -t passivity-cbf .
#   docker run --rm -p 8080:8080 -p 9876:9876 -p 9090:9090 -v "$PWD/recordings:/app/recordings" passivity-cbf
# The Rerun link on the page points at 127.0.0.1:9090 / 9876: publish those ports under the same numbers.
FROM python:3.11-slim-bookworm

WORKDIR /app
COPY . /app
# A project .venv with the package alone (no test extra, no chromium) and its compiled kernels.
RUN bash scripts/setup.sh --serve-only && rm -rf /root/.cache/pip

EXPOSE 8080 9876 9090
VOLUME ["/app/recordings"]
STOPSIGNAL SIGTERM
HEALTHCHECK --interval=30s --timeout=5s --start-period=60s --retries=3 \
    CMD ["scripts/python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8080/', timeout=4)"]
CMD ["scripts/python", "-m", "app.cli", "serve", "--host", "0.0.0.0", "--recordings-dir", "/app/recordings"]
