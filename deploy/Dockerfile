# zuav image: every agent kind runs from it (see ../docker-compose.yml).
FROM python:3.11-slim
WORKDIR /opt/zuav
COPY pyproject.toml README.md LICENSE ./
COPY zuav ./zuav
COPY agents ./agents
COPY scenarios ./scenarios
RUN pip install --no-cache-dir . && python -c "import zuav.cli"
# compile the numerical kernels once at build time (numba caches them next to the sources)
RUN python -c "from zuav.runtime.warmup import warm_up; warm_up()"
ENTRYPOINT ["zuav"]
CMD ["--help"]
