# The image deploy/montecarlo-job.yaml runs: `hil` on the PATH, the
# shipped campaigns in /campaigns-default (the Job mounts its own
# /campaigns from a ConfigMap). Not built by CI (no container runtime
# there); the manifests' commands are tested without it.
#
#   docker build -f deploy/Dockerfile -t hil-gateway:latest .
FROM rust:1.95-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked -p gateway --bin hil

FROM debian:bookworm-slim
COPY --from=build /src/target/release/hil /usr/local/bin/hil
COPY campaigns /campaigns-default
ENTRYPOINT []
CMD ["hil", "--help"]
