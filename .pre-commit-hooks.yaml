# pre-commit hooks provided by pamcert (https://pre-commit.com). Use in a repository with
# design files:
#
#   repos:
#     - repo: https://github.com/<owner>/pamcert
#       rev: v0.1.0
#       hooks:
#         - id: pamcert-check
#
# pamcert-check runs the certificate (model, LMI with its exact proof, tightened sets,
# terminal set, ultimate bound) on every staged design file and blocks the commit unless
# each one certifies. It skips the closed-loop simulation (--no-sim): the certificate takes
# about 1-3 s per design, the scenarios and Monte Carlo runs can take minutes, and a commit
# hook must stay fast, and its summary line says so: "CERTIFIED (certificate only: N
# scenarios not run)". Run the full check (pamcert-check-full, or `pamcert check` in CI).
- id: pamcert-check
  name: pamcert check (certificate)
  description: Certify staged pamcert design files; exit 0 only when every design certifies.
  entry: pamcert check --no-sim --quiet
  language: python
  files: '(^|/)gains[^/]*\.toml$|\.pamcert\.toml$'
  types: [file]
  pass_filenames: true
  require_serial: false
  minimum_pre_commit_version: "3.0.0"

- id: pamcert-check-full
  name: pamcert check (certificate and simulation)
  description: Certify staged design files including the closed-loop scenarios (slow).
  entry: pamcert check --quiet
  language: python
  files: '(^|/)gains[^/]*\.toml$|\.pamcert\.toml$'
  types: [file]
  pass_filenames: true
  stages: [manual]
  minimum_pre_commit_version: "3.0.0"
