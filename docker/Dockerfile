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
RUN pip install --no-cache-dir -c constraints.txt .
CMD ["wheelsim", "demo"]
