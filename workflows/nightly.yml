# Nightly rerun of the tiny pipeline (GitHub Actions syntax; copy to .github/workflows/ to enable it).
# Thanks to the stage cache, a night with no change to the code or configs restores every stage from the
# cache and recomputes nothing; a change recomputes only the stages whose keys changed and what lies downstream.
name: nightly

on:
  schedule:
    - cron: "17 3 * * *"   # every night at 03:17 UTC
  workflow_dispatch: {}     # and on demand

permissions:
  contents: read            # the job reads the repository and writes nothing back

jobs:
  pipeline:
    runs-on: ubuntu-latest
    timeout-minutes: 90
    env:
      CALIBPIPE_QUIET: "1"
      WORKDIR: calibpipe-work
    steps:
      - uses: actions/checkout@692973e3d937129bcbf40652eb9f2f61becf3332 # v4.1.7
        with:
          persist-credentials: false  # no token left in .git/config, which the artifacts could carry

      # Kept at its tag: no stored copy of actions/setup-python establishes a v5 release's commit (its package.json
      # says 5.0.0 in every v5 release); pin it once the SHA of a tag can be checked.
      - uses: actions/setup-python@v5 # zizmor: ignore[unpinned-uses]
        with:
          python-version: "3.11"
          cache: pip

      - name: Install
        run: make .venv/.installed

      - name: Stage keys (the cache key of the work directory)
        run: .venv/bin/calibpipe --config configs/tiny.yaml --workdir "$WORKDIR" status --keys | tee stage-keys.txt

      - name: Restore the pipeline work directory
        uses: actions/cache@5a3ec84eff668545956fd18022155c47e93e2684 # v4.2.3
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

      - uses: actions/upload-artifact@ea165f8d65b6e75b540449e92b4886f43607fa02 # v4.6.2
        if: always()
        with:
          name: nightly-results
          path: artifacts/
          if-no-files-found: warn
