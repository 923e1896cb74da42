# sourced by every device command: the package laid out as installed, the kernel cache, unbuffered output
export PYTHONPATH=/tmp/site:/tmp/pkg WARPMORPH_KERNEL_CACHE=/tmp/wk PYTHONUNBUFFERED=1
export LD_LIBRARY_PATH=/tmp/site/nvidia/cu13/lib:/opt/torch/.venv/lib/python3.12/site-packages/nvidia/cu13/lib:$LD_LIBRARY_PATH
rm -rf /tmp/pkg && mkdir -p /tmp/pkg && cp -r warpmorph /tmp/pkg/ && rm -rf /tmp/pkg/warpmorph/kernels && cp -r kernels /tmp/pkg/warpmorph/kernels
