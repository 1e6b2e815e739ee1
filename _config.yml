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
  - book/_static
  - book/_ext
  - .cache
  - benchmarks
  - data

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

# No public repository URL exists, so no repository, issue or Binder/Colab launch buttons: JB1
# builds those links from a GitHub URL only. book/running.md explains how to run the chapters
# in a local Jupyter instead; the download button offers every chapter as .ipynb (executed,
# with outputs) and as MyST .md (book/_ext/notebook_downloads.py adds the format the theme
# leaves out).
html:
  use_repository_button: false
  use_issues_button: false
  use_edit_page_button: false
  use_download_button: true
  home_page_in_navbar: true

latex:
  latex_documents:
    targetname: book.tex

sphinx:
  extra_extensions:
    - sphinx_proof
    - sphinx_exercise
    - sphinx.ext.autodoc
    - sphinx.ext.napoleon
  local_extensions:
    notebook_downloads: book/_ext
  config:
    # MathJax is served by the book itself (make mathjax copies it from the npm package into
    # book/_static/mathjax); a relative mathjax_path is relative to the HTML's _static folder.
    html_static_path: [book/_static]
    mathjax_path: mathjax/tex-chtml.js
    # The interactive cells show an ipywidget in Jupyter and their static figure in the HTML:
    # never render widget views, never load the widget JavaScript from a CDN.
    nb_mime_priority_overrides:
      - ["*", "application/vnd.jupyter.widget-view+json", null]
    nb_ipywidgets_js: {}
    # API reference (book/api.md): the numpydoc docstrings carry the types.
    autodoc_typehints: none
    autodoc_member_order: bysource
    autodoc_default_options:
      members: true
      show-inheritance: true
    napoleon_google_docstring: false
    napoleon_use_param: false
    napoleon_use_rtype: false
    bibtex_reference_style: author_year
    nb_execution_raise_on_error: true
    nb_execution_show_tb: true
    numfig: true
    autodoc_inherit_docstrings: false
    math_numfig: true
    numfig_secnum_depth: 1
    math_eqref_format: "({number})"
    proof_minimal_theme: false
    # Types in numpydoc docstrings ("ndarray, shape (batch, n)", {"a", "b"}) are split into
    # words that Sphinx tries to cross-reference; without a network there is no intersphinx
    # for numpy or torch. Ignore exactly those: lower-case words (shape, n, batch, optional,
    # callable, array_like, ...), quoted literals, and the numpy, torch and typing names.
    # A mistyped package name (capitalized, or dotted in the package) still fails the build.
    nitpick_ignore_regex:
      - ["py:class", "(numpy|np|npt|torch|collections\\.abc)\\..*"]
      - ["py:obj", "numpy\\..*"]
      - ["py:class", "(NDArray|ArrayLike|FloatArray)"]
      - ["py:class", "[a-z_][a-z0-9_ +*-]*"]
      - ["py:class", ".*[\"'{}].*"]
