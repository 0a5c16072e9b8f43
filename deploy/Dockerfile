# One image for every service of docker-compose.yml.
# BASE: a Debian 12 (bookworm) image with python3 >= 3.11 and python3-venv. The official Python
# image by default; where no image registry is reachable, deploy/base-image.sh makes one with
# debootstrap (`docker build --build-arg BASE=lfd-base:bookworm ...`, what `make compose-test` does).
ARG BASE=python:3.11-slim-bookworm
FROM ${BASE}

# Mesa >= 24.3 (lavapipe) for SAPIEN's CPU rendering comes from bookworm-backports;
# deploy/setup.sh adds it, installs the runtime packages (no test tools) and compiles the
# segmenter's sampler once, so its cache ships in the image. image-prune.sh then removes what
# no service runs (the native viewer binary, C++ headers, the other robots' models).
WORKDIR /app
COPY deploy/setup.sh deploy/image-prune.sh deploy/requirements.lock deploy/marker-map.json deploy/object-shapes.json deploy/
COPY pyproject.toml README.md ./
COPY robot robot
COPY schemas schemas
COPY services services
COPY sim sim
COPY tools tools
ENV LFD_VENV=/opt/venv PYTHON=python3
RUN bash deploy/setup.sh --runtime && bash deploy/image-prune.sh /opt/venv \
    && rm -rf /root/.cache/pip /var/lib/apt/lists/* /var/cache/apt/*.bin /var/cache/apt/archives/*.deb
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1
CMD ["lfd", "--help"]
