# motionmesh services image: the same package every service runs from.
FROM python:3.11-slim
RUN apt-get update && apt-get install -y --no-install-recommends make && rm -rf /var/lib/apt/lists/*
WORKDIR /opt/motionmesh
COPY pyproject.toml README.md ./
COPY motionmesh ./motionmesh
COPY learning ./learning
COPY controller ./controller
COPY robot_bridge ./robot_bridge
COPY recorder ./recorder
COPY configs ./configs
RUN pip install --no-cache-dir -e .
ENTRYPOINT ["motionmesh"]
CMD ["--help"]
