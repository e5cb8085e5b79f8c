// MathJax 3 configuration for pymdownx.arithmatex (generic mode) and the notebooks' markdown
// cells (mkdocs-jupyter: $…$ and $$…$$ inside .jp-RenderedMarkdown); the bundle itself is served
// from this site (docs/_hooks/mathjax.py), never from a CDN.
//
// Everything is ignored except elements of class "arithmatex" and "mathjax-process"; MathJax
// applies the ignore rule again to every child element, so before the first typeset each element
// inside a notebook's markdown cell is given the "mathjax-process" class.
window.MathJax = {
  tex: {
    inlineMath: [["\\(", "\\)"], ["$", "$"]],
    displayMath: [["\\[", "\\]"], ["$$", "$$"]],
    processEscapes: true,
    processEnvironments: true,
  },
  options: {
    ignoreHtmlClass: ".*|",
    processHtmlClass: "arithmatex|mathjax-process",
    enableMenu: false,
  },
  svg: { fontCache: "global" },
  startup: {
    pageReady() {
      document.querySelectorAll(".jp-RenderedMarkdown, .jp-RenderedMarkdown *").forEach((el) => {
        el.classList.add("mathjax-process");
      });
      return MathJax.startup.defaultPageReady();
    },
  },
};
