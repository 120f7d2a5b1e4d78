# syntax=docker/dockerfile:1
# The rpl-powertrain image: rpl, rpl-replay, rpl-learner and rpl-actor on Debian 12 (bookworm).
#   docker build -f deploy/Dockerfile -t rpl-powertrain .        (from the repository root)
# deploy/docker-compose.yml builds it as rpl-powertrain:latest; deploy/k8s/ runs it.

# ---- build: the packages of scripts/setup.sh, a portable Release build (no -march=native) ----
FROM debian:bookworm AS build
# setup.sh installs exactly the packages the project builds and tests with (as root: no sudo).
COPY scripts/setup.sh /src/scripts/setup.sh
RUN bash /src/scripts/setup.sh && rm -rf /var/lib/apt/lists/*
WORKDIR /src
COPY CMakeLists.txt ./
COPY common/ common/
COPY fleet_sim/ fleet_sim/
COPY policy/ policy/
COPY proto/ proto/
COPY replay/ replay/
COPY learner/ learner/
COPY actor/ actor/
COPY bench/ bench/
COPY cli/ cli/
COPY tests/ tests/
COPY fuzz/ fuzz/
RUN cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release -DRPL_NATIVE=OFF \
      -DRPL_BUILD_TESTS=OFF -DRPL_DATA_DIR=/usr/share/rpl/data \
 && cmake --build build \
 && install -m 0755 build/cli/rpl build/replay/rpl-replay build/learner/rpl-learner \
      build/actor/rpl-actor /usr/local/bin/ \
 && strip /usr/local/bin/rpl /usr/local/bin/rpl-replay /usr/local/bin/rpl-learner \
      /usr/local/bin/rpl-actor

# ---- runtime: only the shared libraries the binaries load ----
FROM debian:bookworm-slim AS runtime
# The Debian 12 packages of the binaries' `ldd` libraries (dpkg -S); libc6, libgcc-s1, libstdc++6
# and zlib1g are in the base image. libddsc0debian brings the iceoryx libraries, libgrpc++1.51
# libgrpc29, c-ares and re2.
RUN apt-get update \
 && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
      libgrpc++1.51 libgrpc29 libprotobuf32 libabsl20220623 libc-ares2 libre2-9 libssl3 \
      libddsc0debian libprometheus-cpp-core1.0 libprometheus-cpp-pull1.0 libcivetweb1 \
      libyaml-cpp0.7 libbenchmark1debian libstdc++6 \
 && rm -rf /var/lib/apt/lists/*
COPY --from=build /usr/local/bin/rpl /usr/local/bin/rpl-replay /usr/local/bin/rpl-learner \
     /usr/local/bin/rpl-actor /usr/local/bin/
# Engine maps, gearboxes and drive cycles (fleet_sim reads them through RPL_DATA_DIR).
COPY data/ /usr/share/rpl/data/
# The compose / Kubernetes configs as defaults; docker-compose.yml and the ConfigMaps mount
# their own over them.
COPY deploy/compose/replay.yaml deploy/compose/learner.yaml deploy/compose/actor.yaml \
     deploy/compose/cyclonedds.xml deploy/compose/pki.sh /etc/rpl/
ENV RPL_DATA_DIR=/usr/share/rpl/data \
    CYCLONEDDS_URI=file:///etc/rpl/cyclonedds.xml
# A non-root user owning the state directories (the volumes of the replay checkpoint and the
# learner's out_dir are created from these, with this owner).
RUN groupadd --system --gid 10001 rpl \
 && useradd --system --uid 10001 --gid rpl --home-dir /var/lib/rpl --shell /usr/sbin/nologin rpl \
 && mkdir -p /var/lib/rpl/replay /var/lib/rpl/learner \
 && chown -R rpl:rpl /var/lib/rpl
USER 10001:10001
WORKDIR /var/lib/rpl
# ReplayService, PolicyService, metrics (the ports of deploy/compose/*.yaml).
EXPOSE 50051 50052 9464
CMD ["rpl", "--help"]
