# envbake — `make demo` and `make test` do all the set-up (see README.md).
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed-stamp

.PHONY: install test demo bench clean

# Re-install when the venv is missing or the project's dependencies changed.
$(STAMP): pyproject.toml Makefile
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e '.[test]'
	# An editable install byte-compiles nothing: do it now, so runs under PYTHONDONTWRITEBYTECODE
	# do not compile every module on every start (50 ms of a no-op build).
	$(PY) -m compileall -q envbake
	# ktx-parse (npm) reads our KTX2 files in the tests; skipped where Node.js is missing.
	if command -v npm >/dev/null 2>&1; then \
	  npm install --silent --no-audit --no-fund --prefix $(VENV)/node ktx-parse@2.0.0 || echo "npm install of ktx-parse failed; its tests will skip"; \
	fi
	touch $(STAMP)

install: $(STAMP)

test: install
	$(PY) -m pytest -q

demo: install
	mkdir -p out
	$(VENV)/bin/envbake cubemap sample_hdris/sunset.exr -o out/sunset_cubemap.ktx2
	$(VENV)/bin/envbake info out/sunset_cubemap.ktx2
	$(VENV)/bin/envbake lut -o out/brdf_lut.ktx2
	$(VENV)/bin/envbake info out/brdf_lut.ktx2
	$(VENV)/bin/envbake sdf sample_meshes/torus.obj -o out/torus_sdf.ktx2
	$(VENV)/bin/envbake info out/torus_sdf.ktx2
	$(VENV)/bin/envbake prefilter sample_hdris/sunset.exr -o out/sunset_ibl --skybox
	$(VENV)/bin/envbake preview out/sunset_ibl --lut out/brdf_lut.ktx2 -o out/preview.png
	$(VENV)/bin/envbake preview out/torus_sdf.ktx2 -o out/shadows.png
	$(VENV)/bin/envbake preview out/brdf_lut.ktx2 -o out/lut.png
	$(VENV)/bin/envbake preview out/sunset_ibl --lut out/brdf_lut.ktx2 -o out/preview.html

# The benchmarks' reference tools (py360convert, Open3D, mesh2sdf) are only needed here.
bench: install
	$(PY) -m pip install --quiet -e '.[test,bench]'
	$(PY) -m compileall -q envbake  # modules edited since the install: time them as a wheel runs them
	$(PY) bench/run.py

clean:
	rm -rf out build dist *.egg-info
