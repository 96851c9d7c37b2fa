# GitHub Actions: certify the design files a pull request changes.
#
# Copy to .github/workflows/pamcert.yml in the repository that holds the design files
# (gains*.toml, *.pamcert.toml). On every pull request touching one:
#   1. `pamcert diff --rev origin/<base branch>` on the modified design files: changed
#      parameters and every check before -> after; fails on a regression (a check that
#      passed and no longer does, or a passing margin that more than halved);
#   2. `pamcert check` on every added or modified design file: fails unless each certifies;
#   3. uploads reports/ (HTML design reviews, JUnit XML, JSON) as the "pamcert-reports"
#      artifact, also when a step failed.
# Failing checks appear as annotations on the design-file lines (--format github).
name: pamcert

on:
  pull_request:
    paths:
      - "**/gains*.toml"
      - "**/*.pamcert.toml"

permissions:
  contents: read

jobs:
  certify:
    runs-on: ubuntu-latest
    env:
      # The pull request's base branch, passed through the environment rather than pasted
      # into the scripts (GitHub's advice against script injection).
      BASE_REF: ${{ github.base_ref }}
      # What to install: a release from PyPI, or e.g. "pamcert @ git+https://github.com/<owner>/pamcert@v0.1.0"
      PAMCERT_SPEC: "pamcert==0.1.0"
    steps:
      - uses: actions/checkout@v4
        with:
          fetch-depth: 0 # the base branch's history, for git show origin/<base>:<file>

      - uses: actions/setup-python@v5
        with:
          python-version: "3.12"

      - name: Install pamcert
        run: python -m pip install "$PAMCERT_SPEC"

      - name: Find changed design files
        shell: bash
        run: |
          mkdir -p reports
          git diff --name-only --diff-filter=M "origin/$BASE_REF"...HEAD -- \
            ':(glob)**/gains*.toml' ':(glob)**/*.pamcert.toml' > reports/modified.txt
          git diff --name-only --diff-filter=AMR "origin/$BASE_REF"...HEAD -- \
            ':(glob)**/gains*.toml' ':(glob)**/*.pamcert.toml' > reports/changed.txt
          echo "modified: $(wc -l < reports/modified.txt), added or modified: $(wc -l < reports/changed.txt)"

      - name: pamcert diff against the base branch
        id: diff
        shell: bash
        run: |
          mapfile -t files < reports/modified.txt
          if [ "${#files[@]}" -eq 0 ]; then echo "no modified design file"; exit 0; fi
          pamcert diff --rev "origin/$BASE_REF" "${files[@]}" --format github \
            --junit reports/diff-junit.xml --json reports/diff.json

      - name: pamcert check
        if: ${{ !cancelled() }}
        shell: bash
        run: |
          mapfile -t files < reports/changed.txt
          if [ "${#files[@]}" -eq 0 ]; then echo "no changed design file"; exit 0; fi
          pamcert check "${files[@]}" --jobs 2 --format github \
            --junit reports/junit.xml --json reports/results.json --report reports

      - name: Upload the reports
        if: ${{ !cancelled() }}
        uses: actions/upload-artifact@v4
        with:
          name: pamcert-reports
          path: reports/
          if-no-files-found: ignore
