# The Pushback image: two statically linked binaries and an empty, writable /runs, on nothing.
# Built by deploy/build.sh, whose context holds exactly what is copied here.
FROM scratch
COPY pushback pushback-actor /
COPY --chown=65532:65532 runs /runs
# No shell, no libc, no users file: run as a numeric unprivileged user.
USER 65532:65532
ENV RAYON_NUM_THREADS=1
EXPOSE 50051
ENTRYPOINT ["/pushback"]
CMD ["--help"]
