# zuav image: every agent kind runs from it (see ../docker-compose.yml).
FROM python:3.11-slim
WORKDIR /opt/zuav
COPY pyproject.toml README.md LICENSE ./
COPY zuav ./zuav
COPY agents ./agents
COPY scenarios ./scenarios
RUN pip install --no-cache-dir . && python -c "import zuav.cli"
# compile the numerical kernels once at build time (numba caches them next to the sources)
RUN python -c "from zuav.scenario import load_scenario; from zuav.runtime.distributed import warm_up_compiled_kernels; warm_up_compiled_kernels(load_scenario('scenarios/demo.toml'))"
ENTRYPOINT ["zuav"]
CMD ["--help"]
