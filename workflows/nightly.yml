# Nightly rerun of the tiny pipeline (GitHub Actions syntax; copy to .github/workflows/ to enable it).
# Thanks to the stage cache, a night with no change to the code or configs restores every stage from the
# cache and recomputes nothing; a change recomputes only the stages whose keys changed and what lies downstream.
name: nightly

on:
  schedule:
    - cron: "17 3 * * *"   # every night at 03:17 UTC
  workflow_dispatch: {}     # and on demand

jobs:
  pipeline:
    runs-on: ubuntu-latest
    timeout-minutes: 90
    env:
      CALIBPIPE_QUIET: "1"
      WORKDIR: calibpipe-work
    steps:
      - uses: actions/checkout@v4

      - uses: actions/setup-python@v5
        with:
          python-version: "3.11"
          cache: pip

      - name: Install
        run: make .venv/.installed

      - name: Stage keys (the cache key of the work directory)
        run: .venv/bin/calibpipe --config configs/tiny.yaml --workdir "$WORKDIR" status --keys | tee stage-keys.txt

      - name: Restore the pipeline work directory
        uses: actions/cache@v4
        with:
          path: calibpipe-work
          key: calibpipe-work-${{ hashFiles('stage-keys.txt') }}
          restore-keys: calibpipe-work-

      - name: Status before the run (what is cached, what is stale and why)
        run: .venv/bin/calibpipe --config configs/tiny.yaml --workdir "$WORKDIR" status

      - name: Tests
        run: make test

      - name: Tiny pipeline end to end
        run: make demo WORKDIR="$WORKDIR"

      - name: Metric regression check
        run: .venv/bin/calibpipe --config configs/tiny.yaml --workdir "$WORKDIR" check-regression workflows/regression.yaml

      - name: Collect artifacts
        if: always()
        run: |
          mkdir -p artifacts
          find "$WORKDIR" \( -name 'report.json' -o -name 'summary.json' -o -name 'metrics.json' -o -name 'table.md' \
               -o -name 'manifest.json' -o -name '*overlay*.png' -o -name '*edges*.png' -o -name '*.png' -path '*train*' \) \
               -exec cp --parents {} artifacts/ \; || true

      - uses: actions/upload-artifact@v4
        if: always()
        with:
          name: nightly-results
          path: artifacts/
          if-no-files-found: warn
