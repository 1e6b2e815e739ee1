# Jupyter Book 1 configuration: https://jupyterbook.org/en/stable/customize/config.html
title: Neural operators for PDE backstepping
author: The nobackstep-tutorial authors
copyright: "2026"
logo: ""
only_build_toc_files: true
exclude_patterns:
  - _build
  - .venv
  - .pytest_cache
  - "**.ipynb_checkpoints"
  - README.md

execute:
  execute_notebooks: force
  timeout: 600
  allow_errors: false
  stderr_output: show

parse:
  myst_enable_extensions:
    - amsmath
    - dollarmath
    - colon_fence
    - deflist
    - substitution

bibtex_bibfiles:
  - book/references.bib

html:
  use_repository_button: false
  use_download_button: true
  home_page_in_navbar: true

latex:
  latex_documents:
    targetname: book.tex

sphinx:
  extra_extensions:
    - sphinx_proof
    - sphinx.ext.autodoc
    - sphinx.ext.napoleon
  config:
    bibtex_reference_style: author_year
    nb_execution_raise_on_error: true
    nb_execution_show_tb: true
    numfig: true
    math_numfig: true
    numfig_secnum_depth: 1
    math_eqref_format: "({number})"
    proof_minimal_theme: false
    nitpick_ignore_regex:
      - ["py:class", "(numpy|np|npt)\\..*"]
      - ["py:class", "(NDArray|ArrayLike|FloatArray|optional|callable|array_like|ndarray)"]
