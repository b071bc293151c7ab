# sonia-control: SONIA's control process, ROS 1 compatible, installed from PyPI alone (no ROS in the image).
# Builds for amd64 and arm64 (the sub's computer): docker buildx build --platform linux/amd64,linux/arm64 -f docker/Dockerfile .
FROM python:3.11-slim-bookworm

ARG SONIA_UID=50000
ENV PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    VENV=/opt/sonia-control/.venv \
    PROC_CONTROL_PYTHON=/opt/sonia-control/.venv/bin/python \
    PATH=/opt/sonia-control/.venv/bin:$PATH

RUN groupadd --gid "${SONIA_UID}" sonia \
    && useradd --uid "${SONIA_UID}" --gid sonia --create-home --shell /bin/bash sonia \
    && usermod -aG dialout sonia

WORKDIR /opt/sonia-control
COPY pyproject.toml README.md LICENSE ./
COPY scripts/ scripts/
COPY proc_control/ proc_control/
COPY drivers/ drivers/
COPY bag_tools/ bag_tools/
COPY sim/ sim/
COPY docker/entrypoint.sh /usr/local/bin/proc-control-entrypoint
# The same install step as the README's (scripts/setup.sh): one source of truth.
RUN bash scripts/setup.sh && chown -R sonia:sonia /opt/sonia-control

USER 50000:50000
ENV AUV=LOCAL LOCAL_AUV=AUV8
HEALTHCHECK --interval=10s --timeout=5s --start-period=20s --retries=3 \
    CMD ["python", "-m", "proc_control", "status"]
ENTRYPOINT ["/usr/local/bin/proc-control-entrypoint"]
