# Set-up and the two everyday commands: `make book` and `make test`.
#
# Set-up is idempotent: each step is skipped when its result is already there.
#   .venv               the Python environment with the package and its book/test dependencies
#   book/_static/mathjax MathJax, from the npm registry, served by the book itself (offline math)
#   chromium            Debian's headless browser, for the test that looks at the built pages
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
MATHJAX_VERSION := 3.2.2
MATHJAX := book/_static/mathjax
MATHJAX_STAMP := $(MATHJAX)/.mathjax-$(MATHJAX_VERSION)
# The parts of MathJax's es5 bundle that tex-chtml.js loads (itself, its TeX extensions, the
# CHTML fonts, the menu and the accessibility modules it offers).
MATHJAX_PARTS := tex-chtml.js input output/chtml a11y ui sre
# apt-get needs root; use sudo when not already root.
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
APT_INSTALL := DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -q
# The benchmark scripts (in benchmarks/) that the appendix reads, and the longer ones behind
# the training comparisons of Chapters 3, 5 and 6.
BENCHMARKS := bench_kernels.py bench_pide.py bench_operators.py bench_training.py bench_adaptive.py \
	bench_rd.py bench_ball.py bench_rd_operator.py
TRAINING_BENCHMARKS := bench_deeponet.py bench_feedback.py compare_pide_operators.py training_scatter.py \
	compare_rd_operators.py

.PHONY: install mathjax browser book test lab chapter-times benchmarks benchmarks-all clean

# constraints.txt pins the versions that reproduce the shipped weights (torch 2.13.0, numpy,
# scipy); pyproject.toml only states the compatible ranges.
CONSTRAINTS := constraints.txt

$(STAMP): pyproject.toml $(CONSTRAINTS)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) -e ".[test]"
	touch $(STAMP)

$(MATHJAX_STAMP):
	@command -v npm >/dev/null || { $(SUDO) apt-get update -q && $(APT_INSTALL) npm; }
	rm -rf $(MATHJAX) .cache/mathjax
	npm install --silent --no-audit --no-fund --prefix .cache/mathjax mathjax@$(MATHJAX_VERSION)
	for part in $(MATHJAX_PARTS); do \
		mkdir -p $(MATHJAX)/$$(dirname $$part) && \
		cp -r .cache/mathjax/node_modules/mathjax/es5/$$part $(MATHJAX)/$$part || exit 1; \
	done
	cp .cache/mathjax/node_modules/mathjax/LICENSE $(MATHJAX)/LICENSE
	touch $@

## MathJax in book/_static/mathjax (npm), so that the built book renders math offline.
mathjax: $(MATHJAX_STAMP)

## Debian's Chromium, for tests/test_browser.py (installed only when missing).
browser:
	@command -v chromium >/dev/null || { $(SUDO) apt-get update -q && $(APT_INSTALL) chromium; }

install: $(STAMP) mathjax browser

## Build the HTML book into _build/html, executing every chapter; warnings are errors.
book: $(STAMP) mathjax
	$(BIN)/jupyter-book build . --warningiserror --nitpick --keep-going

## Unit tests, ruff, every chapter under nbval, then the book build (-W -n) from those runs,
## then headless Chromium on the built pages.
test: $(STAMP) mathjax browser
	$(BIN)/pytest

## JupyterLab (the optional [lab] extra) to run the chapters yourself; open them from book/
## with a right-click, Open With > Jupytext Notebook.
lab: $(STAMP)
	@test -x $(BIN)/jupyter-lab || \
		$(BIN)/python -m pip install --quiet -c $(CONSTRAINTS) -e ".[test,lab]"
	$(BIN)/jupyter lab

## Execute every chapter once and record its wall time in benchmarks/results/chapter_times.json.
chapter-times: $(STAMP)
	$(BIN)/python benchmarks/chapter_times.py

## The appendix's benchmarks (about 15 minutes): print tables, rewrite benchmarks/results/*.json.
benchmarks: $(STAMP)
	cd benchmarks && for script in $(BENCHMARKS); do ../$(BIN)/python $$script || exit 1; done

## Also the chapters' training comparisons (about an hour more on two cores).
benchmarks-all: $(STAMP)
	cd benchmarks && for script in $(BENCHMARKS) $(TRAINING_BENCHMARKS); do \
		../$(BIN)/python $$script || exit 1; done

clean:
	rm -rf _build
