# The demo world as containers: a router, the lockstep clock, four UAVs, a recorder and the live view
# (Foxglove: open ws://localhost:8765).
# Build and run elsewhere with `docker compose up --build`; the recording lands in ./runs/.
x-zuav: &zuav
  image: zuav:latest
  build:
    context: .
    dockerfile: deploy/Dockerfile
  depends_on: [router]

services:
  router:
    image: zuav:latest
    build:
      context: .
      dockerfile: deploy/Dockerfile
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    ports: ["7447:7447"]

  recorder:
    <<: *zuav
    command: ["record", "--scenario", "scenarios/demo.toml", "--out", "/runs/demo.mcap", "--connect", "tcp/router:7447"]
    volumes: ["./runs:/runs"]

  view:
    <<: *zuav
    command: ["view", "--scenario", "scenarios/demo.toml", "--host", "0.0.0.0", "--port", "8765",
              "--connect", "tcp/router:7447"]
    ports: ["8765:8765"]

  uav1:
    <<: *zuav
    command: ["uav", "--id", "1", "--scenario", "scenarios/demo.toml", "--connect", "tcp/router:7447"]
  uav2:
    <<: *zuav
    command: ["uav", "--id", "2", "--scenario", "scenarios/demo.toml", "--connect", "tcp/router:7447"]
  uav3:
    <<: *zuav
    command: ["uav", "--id", "3", "--scenario", "scenarios/demo.toml", "--connect", "tcp/router:7447"]
  uav4:
    <<: *zuav
    command: ["uav", "--id", "4", "--scenario", "scenarios/demo.toml", "--connect", "tcp/router:7447"]

  clock:
    <<: *zuav
    command: ["clock", "--scenario", "scenarios/demo.toml", "--expect", "recorder/0", "--start-timeout", "120",
              "--connect", "tcp/router:7447"]
    depends_on: [router, recorder, uav1, uav2, uav3, uav4]
