# One image for every service of docker-compose.yml.
FROM python:3.11-slim-bookworm

# Mesa >= 24.3 (lavapipe) for SAPIEN's CPU rendering comes from bookworm-backports;
# deploy/setup.sh adds it. The image's Python is used for the venv.
WORKDIR /app
COPY deploy/setup.sh deploy/requirements.lock deploy/marker-map.json deploy/
COPY pyproject.toml README.md ./
COPY robot robot
COPY schemas schemas
COPY services services
COPY sim sim
COPY tools tools
ENV LFD_VENV=/opt/venv PYTHON=python3
RUN bash deploy/setup.sh && rm -rf /root/.cache/pip /var/lib/apt/lists/*
ENV PATH=/opt/venv/bin:$PATH \
    PYTHONUNBUFFERED=1
CMD ["lfd", "--help"]
