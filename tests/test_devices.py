"""What `import possjax` relies on inside JAX and MJX: a JAX release that moves a private API fails here, by name,
instead of silently making every run slower."""

import jax

from possjax import devices


def test_every_private_api_possjax_hooks_into_is_there():
    assert devices.missing_private_apis() == [], (
        "possjax uses these private JAX/MJX APIs (possjax/devices.py PRIVATE_APIS); this installation lacks them, "
        "so the hooks that use them do nothing: pin the tested jax/jaxlib/mujoco versions or port the hooks")


def test_the_threefry_hook_is_in_place_on_cpu():
    """The unrolled lowering is registered: a random draw's CPU program has no while loop (JAX's own lowering
    emits a 5-trip loop per threefry call)."""
    devices.unroll_threefry_on_cpu()
    text = jax.jit(lambda k: jax.random.normal(k, (4,))).lower(jax.random.PRNGKey(0)).as_text()
    assert "stablehlo.while" not in text
