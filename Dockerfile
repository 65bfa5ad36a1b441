# Production image of the cuffwatch server. Packages come from scripts/packages.txt (the same list
# scripts/setup reads), so the image and a developer machine cannot drift.
# CI does not build this image (CI has no container engine); build it with: docker build -t cuffwatch .
# It is built for x86-64-v3 processors (AVX2, FMA; README, "Processors"), whatever machine builds it.

FROM debian:12-slim AS build
COPY scripts/packages.txt scripts/lib.sh /src/scripts/
RUN bash -c 'source /src/scripts/lib.sh \
    && apt-get update -q \
    && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $(packages_in build) \
    && rm -rf /var/lib/apt/lists/*'
COPY . /src
RUN cmake -S /src -B /build -DCMAKE_BUILD_TYPE=Release -DBUILD_TESTING=OFF -DCUFFWATCH_BUILD_BENCH=OFF -DCUFFWATCH_X86_LEVEL=x86-64-v3 \
      -DCUFFWATCH_WEB_ROOT=/usr/local/share/cuffwatch/web -DCUFFWATCH_MODELS_DIR=/usr/local/share/cuffwatch/models \
      -DCMAKE_INSTALL_PREFIX=/usr/local \
    && cmake --build /build -j "$(nproc)" --target cuffwatch \
    && cmake --install /build --strip

FROM debian:12-slim AS runtime
COPY scripts/packages.txt scripts/lib.sh /tmp/scripts/
RUN bash -c 'source /tmp/scripts/lib.sh \
    && apt-get update -q \
    && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $(packages_in runtime) \
    && rm -rf /var/lib/apt/lists/* /tmp/scripts' \
    && useradd --system --uid 10001 --home-dir /var/lib/cuffwatch --create-home cuffwatch
COPY --from=build /usr/local/bin/cuffwatch /usr/local/bin/cuffwatch
COPY --from=build /usr/local/share/cuffwatch /usr/local/share/cuffwatch
COPY NOTICE /usr/local/share/cuffwatch/NOTICE
USER cuffwatch
WORKDIR /var/lib/cuffwatch
VOLUME /var/lib/cuffwatch
EXPOSE 8080
HEALTHCHECK --interval=30s --timeout=3s --start-period=10s --retries=3 \
  CMD curl -fsS http://127.0.0.1:8080/api/v1/health || exit 1
ENTRYPOINT ["/usr/local/bin/cuffwatch", "--host", "0.0.0.0", "--port", "8080", "--data-dir", "/var/lib/cuffwatch"]
