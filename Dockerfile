# One image for the service and the workers.
FROM python:3.11-slim
WORKDIR /app
RUN pip install --no-cache-dir torch==2.13.0 --index-url https://download.pytorch.org/whl/cpu
COPY pyproject.toml setup.py README.md ./
COPY beaconlib beaconlib
COPY service service
COPY migrations migrations
COPY worker worker
RUN pip install --no-cache-dir .
ENV BEACON_HOST=0.0.0.0
EXPOSE 8000
CMD ["beacon-service", "serve"]
