# Copy to .github/workflows/nightly.yml in a fork with a self-hosted GPU runner labelled `gpu`.
# docs/NIGHTLY.md explains what it keeps and why.
name: nightly
on:
  schedule:
    - cron: "0 1 * * *"
  workflow_dispatch: {}
jobs:
  nightly:
    runs-on: [self-hosted, gpu]
    timeout-minutes: 720
    env:
      NIGHTLY_HOME: ${{ github.workspace }}/../replicate-nightly   # outside the checkout: history survives
    steps:
      - uses: actions/checkout@v4
      - name: install
        run: pip install -e .
      - name: replicate nightly
        run: replicate nightly --out "$NIGHTLY_HOME/nightly"
      - name: reports
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: nightly-reports
          path: |
            ${{ env.NIGHTLY_HOME }}/nightly/history.csv
            ${{ env.NIGHTLY_HOME }}/nightly/*/*/*/report.md
            ${{ env.NIGHTLY_HOME }}/nightly/*/*/*/report.json
