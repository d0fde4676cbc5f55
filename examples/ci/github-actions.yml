# GitHub Actions: test BS2 firmware on every push without hardware.
# Copy to .github/workflows/firmware.yml in your firmware's repository; the paths below are
# those of stampgen's examples/ (hello.bs2, its scenario and its pytest test).
name: firmware
on: [push, pull_request]

jobs:
  virtual-bs2:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with:
          python-version: "3.12"
      - name: Install stampgen (and pytest, for its plugin)
        run: python -m pip install stampgen pytest
      - name: Scenario (exit 1 if a step fails, 2 if the file is invalid)
        run: stampgen test examples/hello.toml --junit reports/scenario.xml
      - name: pytest with the bs2 fixture
        run: python -m pytest examples/test_hello.py --junitxml reports/pytest.xml
      - name: The broken variant must be caught (exit 1, not 0 nor 2)
        run: |
          set +e
          stampgen test examples/hello_broken.toml
          test $? -eq 1
      - name: Keep the reports
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: firmware-test-reports
          path: reports/
