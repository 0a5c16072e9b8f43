# One image for every service of docker-compose.yml.
# BASE: a Debian 12 (bookworm) image with python3 >= 3.11 and python3-venv. The official Python
# image by default; where no image registry is reachable, deploy/base-image.sh makes one with
# debootstrap (`docker build --build-arg BASE=lfd-base:bookworm ...`, what `make compose-test` does).
ARG BASE=python:3.11-slim-bookworm
FROM ${BASE}

# 1. The dependencies, a layer that changes only with the lock: Mesa >= 24.3 (lavapipe) for
#    SAPIEN's CPU rendering (deploy/setup.sh adds bookworm-backports for it), libgomp1 and the
#    pinned Python packages without the test tools; image-prune.sh then removes what no service
#    runs (the native viewer binary, C++ headers, the other robots' models, GPU drivers).
WORKDIR /app
COPY deploy/setup.sh deploy/image-prune.sh deploy/requirements.lock deploy/
COPY pyproject.toml README.md ./
ENV LFD_VENV=/opt/venv PYTHON=python3
RUN bash deploy/setup.sh --runtime --deps-only --no-warmup && bash deploy/image-prune.sh /opt/venv \
    && rm -rf /root/.cache/pip /var/lib/apt/lists/* /var/cache/apt/*.bin /var/cache/apt/archives/*.deb

# 2. The project, and the segmenter's sampler compiled once, so its cache ships in the image
#    (a machine's first segmentation would otherwise wait 1-2 min for numba).
COPY deploy/marker-map.json deploy/object-shapes.json deploy/
COPY robot robot
COPY schemas schemas
COPY services services
COPY sim sim
COPY tools tools
RUN /opt/venv/bin/python -m pip install -q --no-deps -e . 2>/dev/null && /opt/venv/bin/python -c 'import tools.cli' \
    && /opt/venv/bin/python -m services.segmenter.warmup && rm -rf /root/.cache/pip
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1
CMD ["lfd", "--help"]
