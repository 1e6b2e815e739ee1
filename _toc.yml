# Table of contents: https://jupyterbook.org/en/stable/structure/toc.html
format: jb-book
root: book/intro
parts:
  - caption: The paper, chapter by chapter
    numbered: true
    chapters:
      - file: book/01_kernel
      - file: book/03_deeponet
  - caption: Reference
    chapters:
      - file: book/bibliography
