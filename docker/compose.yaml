# The service beside a mock vehicle. The vehicle listens on UDP 14550; the service may upload to it
# only because its connection string is on the allowlist.
services:
  lowobs:
    image: localhost/lowobs:latest
    build:
      context: ..
      dockerfile: docker/Dockerfile
    environment:
      LOWOBS_API_TOKEN: ${LOWOBS_API_TOKEN:?set LOWOBS_API_TOKEN}
      LOWOBS_UPLOAD_ALLOWLIST: udpout:vehicle:14550
      LOWOBS_WORKERS: "2"
    ports:
      - "127.0.0.1:8080:8080"
    volumes:
      - lowobs-data:/var/lib/lowobs/data
    depends_on:
      - vehicle
  vehicle:
    image: localhost/lowobs:latest
    command: ["lowobs", "mock-vehicle", "--connection", "udpin:0.0.0.0:14550", "--time-scale", "50"]
volumes:
  lowobs-data:
