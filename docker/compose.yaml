# motionmesh under docker compose: a Zenoh router and the services as its clients, outputs on the
# `runs` volume. From the repository's root:
#   docker compose -f docker/compose.yaml up
# `demos` and `learn` run once (the box model into /data/box.mmm), then the robot bridge
# (PyBullet, real time), the controller and the recorder run the motion; the recording is
# /data/run.rrd in the volume. Operators join from the host through the published port:
#   motionmesh status --zenoh-config configs/zenoh/client.json5
x-motionmesh: &motionmesh
  build:
    context: ..
    dockerfile: docker/Dockerfile
  image: motionmesh:latest
  volumes:
    - runs:/data
    - ../configs:/opt/motionmesh/configs:ro
  depends_on:
    - router

services:
  router:
    # pinned to the Zenoh release of the eclipse-zenoh package the services run (1.x wire)
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/zenoh/router.json5"]
    volumes:
      - ./zenoh/router.json5:/zenoh/router.json5:ro
    ports:
      - "7447:7447"

  demos:
    <<: *motionmesh
    command: ["demos", "generate", "--scenario", "box", "--out", "/data/demos"]

  learn:
    <<: *motionmesh
    command: ["learn", "--demos", "/data/demos", "--scenario", "box", "--robot", "hrp4", "--out", "/data/box.mmm",
              "--quiet"]
    depends_on:
      demos:
        condition: service_completed_successfully

  learning-service:
    <<: *motionmesh
    # serves the model learned offline, so that the recorder draws its mesh
    command: ["learning-service", "--store", "/data/models", "--add", "/data/box.mmm",
              "--config", "/opt/motionmesh/configs/services.toml",
              "--zenoh-config", "/opt/motionmesh/configs/zenoh/compose-client.json5"]
    depends_on:
      router:
        condition: service_started
      learn:
        condition: service_completed_successfully

  recorder:
    <<: *motionmesh
    command: ["recorder", "--robot", "hrp4", "--scenario", "box", "--out", "/data/run.rrd",
              "--config", "/opt/motionmesh/configs/services.toml",
              "--zenoh-config", "/opt/motionmesh/configs/zenoh/compose-client.json5"]
    # on stop it writes what it has queued (most of a run on a loaded machine) before rerun's footer
    stop_grace_period: 2m

  bridge:
    <<: *motionmesh
    command: ["bridge", "--robot", "hrp4", "--scene-model", "/data/box.mmm", "--duration", "30",
              "--wait-for-controller", "120", "--config", "/opt/motionmesh/configs/services.toml",
              "--zenoh-config", "/opt/motionmesh/configs/zenoh/compose-client.json5"]
    depends_on:
      learn:
        condition: service_completed_successfully

  controller:
    <<: *motionmesh
    command: ["controller", "--robot", "hrp4", "--scenario", "box", "--model", "/data/box.mmm", "--start-at", "0.5",
              "--config", "/opt/motionmesh/configs/services.toml",
              "--zenoh-config", "/opt/motionmesh/configs/zenoh/compose-client.json5"]
    depends_on:
      learn:
        condition: service_completed_successfully

volumes:
  runs:
