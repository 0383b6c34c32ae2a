# zuav image: every agent kind runs from it (see ../docker-compose.yml).
FROM python:3.11-slim
WORKDIR /opt/zuav
COPY pyproject.toml setup.py README.md LICENSE ./
COPY zuav ./zuav
COPY agents ./agents
COPY attacks ./attacks
COPY scenarios ./scenarios
# a regular install; the sources are removed after it so that nothing run from /opt/zuav imports them
RUN pip install --no-cache-dir . && rm -rf zuav agents attacks build setup.py \
    && python -P -c "import zuav.cli, zuav.mavlink.endpoint, zuav.attacks.gnss, zuav.agents.uav"
# compile the numerical kernels once at build time (numba caches them next to the installed sources)
RUN python -P -c "from zuav.runtime.warmup import warm_up; warm_up()"
ENTRYPOINT ["zuav"]
CMD ["--help"]
