# WheelSim on the simulated rig, in a container (the same steps as ./scripts/start).
# Not built here: this machine has the docker client but no engine. The real-time loop
# wants `--cap-add SYS_NICE --cap-add IPC_LOCK` (SCHED_FIFO and mlockall); without them it
# falls back to normal scheduling and says so in its status.
FROM python:3.11-slim-bookworm
WORKDIR /opt/wheelsim
COPY pyproject.toml constraints.txt README.md ./
COPY app ./app
COPY engine ./engine
COPY drivers ./drivers
COPY scripts ./scripts
# Installed in place (editable) so the compiled hot path in /opt/wheelsim/.native sits
# beside the packages it was built from (drivers/native.py); gcc only for that build.
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev \
 && pip install --no-cache-dir -c constraints.txt -e . mypy setuptools \
 && python scripts/build_native.py \
 && apt-get purge -y gcc libc6-dev && apt-get autoremove -y && rm -rf /var/lib/apt/lists/*
CMD ["wheelsim", "demo"]
