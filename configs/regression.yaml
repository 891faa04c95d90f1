# Limits the nightly workflow checks with `calibpipe --config configs/tiny.yaml check-regression configs/regression.yaml`.
# Each check reads a JSON file of a cached stage; see pipeline/regression.py for the format.
# The evaluation stage (issue 5) adds its metrics here once it exists; until then there is nothing to check.
checks: []
