//! numpy arrays in and out: each input is checked (type, dtype, shape, emptiness, finiteness)
//! with a `ValueError` that names the argument, then copied once into the Rust type.

use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{
    Element, IntoPyArray, PyArray1, PyArray2, PyArray3, PyArrayDescrMethods, PyArrayDyn,
    PyArrayMethods, PyUntypedArray, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use st_core::{DepthMap, Rgb8Image};

/// An argument as a numpy array, or a `TypeError` naming it.
fn untyped<'a, 'py>(
    obj: &'a Bound<'py, PyAny>,
    name: &str,
    what: &str,
) -> PyResult<&'a Bound<'py, PyUntypedArray>> {
    obj.cast::<PyUntypedArray>().map_err(|_| {
        let ty = obj
            .get_type()
            .name()
            .map_or_else(|_| "?".to_owned(), |n| n.to_string());
        PyTypeError::new_err(format!("{name}: expected a numpy array {what}, got {ty}"))
    })
}

/// The array's elements in C order, copied once (directly when it is C-contiguous).
fn elements<T: Element + Copy>(arr: &Bound<'_, PyUntypedArray>) -> PyResult<Vec<T>> {
    let typed = arr.cast::<PyArrayDyn<T>>()?;
    let ro = typed.readonly();
    Ok(match ro.as_slice() {
        Ok(s) => s.to_vec(),
        Err(_) => ro.as_array().iter().copied().collect(),
    })
}

/// The elements of a float32 (as they are) or float64 (rounded) array as f32; another dtype is an
/// error naming `name` and what was expected (`what`).
fn f32_elements(arr: &Bound<'_, PyUntypedArray>, name: &str, what: &str) -> PyResult<Vec<f32>> {
    if dtype_is::<f32>(arr) {
        return elements::<f32>(arr);
    }
    if dtype_is::<f64>(arr) {
        #[allow(clippy::cast_possible_truncation)]
        return Ok(elements::<f64>(arr)?
            .into_iter()
            .map(|x| x as f32)
            .collect());
    }
    Err(PyValueError::new_err(format!(
        "{name}: expected {what}, got dtype {}",
        dtype_name(arr)
    )))
}

fn dtype_is<T: Element>(arr: &Bound<'_, PyUntypedArray>) -> bool {
    arr.dtype().is_equiv_to(&T::get_dtype(arr.py()))
}

/// The dtype's name (`uint8`, `float32`, ...).
pub fn dtype_name(arr: &Bound<'_, PyUntypedArray>) -> String {
    arr.dtype()
        .str()
        .map_or_else(|_| "?".to_owned(), |s| s.to_string())
}

/// An RGB image from a uint8 `[H, W, 3]` array.
pub fn rgb(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Rgb8Image> {
    let arr = untyped(obj, name, "uint8 [H, W, 3]")?;
    if !dtype_is::<u8>(arr) {
        return Err(PyValueError::new_err(format!(
            "{name}: expected dtype uint8 (an RGB image), got {}",
            dtype_name(arr)
        )));
    }
    let (h, w) = match arr.shape() {
        [h, w, 3] if *h > 0 && *w > 0 => (*h, *w),
        s => {
            return Err(PyValueError::new_err(format!(
                "{name}: expected shape [H, W, 3] with H, W > 0, got {s:?}"
            )))
        }
    };
    Rgb8Image::from_raw(w, h, elements::<u8>(arr)?)
        .map_err(|e| PyValueError::new_err(format!("{name}: {e}")))
}

/// A metric depth map from a float32 (or float64) `[H, W]` array of finite, non-negative
/// metres (0 = no depth); `size` `(W, H)` is the image it must match, when given.
pub fn depth(
    obj: &Bound<'_, PyAny>,
    name: &str,
    size: Option<(usize, usize)>,
) -> PyResult<DepthMap> {
    let arr = untyped(obj, name, "float32 [H, W] (metres)")?;
    let (h, w) = match arr.shape() {
        [h, w] if *h > 0 && *w > 0 => (*h, *w),
        s => {
            return Err(PyValueError::new_err(format!(
                "{name}: expected shape [H, W] with H, W > 0, got {s:?}"
            )))
        }
    };
    if let Some((iw, ih)) = size {
        if (w, h) != (iw, ih) {
            return Err(PyValueError::new_err(format!(
                "{name}: shape [{h}, {w}] does not match the image [{ih}, {iw}]"
            )));
        }
    }
    let data: Vec<f32> = if dtype_is::<f32>(arr) {
        elements::<f32>(arr)?
    } else if dtype_is::<f64>(arr) {
        #[allow(clippy::cast_possible_truncation)]
        let v = elements::<f64>(arr)?
            .into_iter()
            .map(|x| x as f32)
            .collect();
        v
    } else {
        return Err(PyValueError::new_err(format!(
            "{name}: expected float32 metres, got dtype {} (depth in millimetres: divide by \
             1000 and convert to float32)",
            dtype_name(arr)
        )));
    };
    if let Some(i) = data.iter().position(|d| !d.is_finite() || *d < 0.0) {
        return Err(PyValueError::new_err(format!(
            "{name}: pixel (row {}, column {}) is {}: depth must be finite and >= 0 metres \
             (0 marks a pixel without depth)",
            i / w,
            i % w,
            data[i]
        )));
    }
    DepthMap::from_raw(w, h, data).map_err(|e| PyValueError::new_err(format!("{name}: {e}")))
}

/// Points `[x, y]` from a float `[N, 2]` array of finite pixel positions (N may be 0 when
/// `allow_empty`).
pub fn points(obj: &Bound<'_, PyAny>, name: &str, allow_empty: bool) -> PyResult<Vec<[f32; 2]>> {
    let arr = untyped(obj, name, "float32 [N, 2] (pixel x, y)")?;
    let n = match arr.shape() {
        [n, 2] if *n > 0 || allow_empty => *n,
        s => {
            return Err(PyValueError::new_err(format!(
                "{name}: expected shape [N, 2] (pixel x, y){}, got {s:?}",
                if allow_empty { "" } else { " with N > 0" }
            )))
        }
    };
    let flat = f32_elements(arr, name, "float32 pixel positions")?;
    if let Some(i) = flat.iter().position(|v| !v.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{name}: point {} has a non-finite coordinate",
            i / 2
        )));
    }
    Ok((0..n).map(|i| [flat[2 * i], flat[2 * i + 1]]).collect())
}

/// A 7-D action from a float array of shape `[7]`.
pub fn action(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<[f32; 7]> {
    let arr = untyped(obj, name, "float32 [7]")?;
    if arr.shape() != [7] {
        return Err(PyValueError::new_err(format!(
            "{name}: expected shape [7] ([dx, dy, dz, rx, ry, rz, gripper]), got {:?}",
            arr.shape()
        )));
    }
    let v = f32_elements(arr, name, "a float array")?;
    let mut a = [0.0f32; 7];
    a.copy_from_slice(&v);
    if a.iter().any(|x| !x.is_finite()) {
        return Err(PyValueError::new_err(format!(
            "{name}: every component must be finite, got {a:?}"
        )));
    }
    Ok(a)
}

/// A float vector from a 1-D float array (any length).
pub fn vector_f64(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<Vec<f64>> {
    let arr = untyped(obj, name, "float [N]")?;
    if arr.ndim() != 1 {
        return Err(PyValueError::new_err(format!(
            "{name}: expected a 1-D array, got shape {:?}",
            arr.shape()
        )));
    }
    if dtype_is::<f64>(arr) {
        elements::<f64>(arr)
    } else if dtype_is::<f32>(arr) {
        Ok(elements::<f32>(arr)?.into_iter().map(f64::from).collect())
    } else {
        Err(PyValueError::new_err(format!(
            "{name}: expected a float array, got dtype {}",
            dtype_name(arr)
        )))
    }
}

/// The array as a float32 `[3, 3]` or `[4]` intrinsics `(fx, fy, cx, cy)`.
pub fn intrinsics(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<st_core::Intrinsics> {
    let arr = untyped(obj, name, "float [3, 3] or [4]")?;
    let shape = arr.shape().to_vec();
    let v: Vec<f64> = if dtype_is::<f64>(arr) {
        elements::<f64>(arr)?
    } else if dtype_is::<f32>(arr) {
        elements::<f32>(arr)?.into_iter().map(f64::from).collect()
    } else {
        return Err(PyValueError::new_err(format!(
            "{name}: expected a float array, got dtype {}",
            dtype_name(arr)
        )));
    };
    #[allow(clippy::cast_possible_truncation)]
    let f = |i: usize| v[i] as f32;
    match shape.as_slice() {
        [3, 3] => Ok(st_core::Intrinsics::new(f(0), f(4), f(2), f(5))),
        [4] => Ok(st_core::Intrinsics::new(f(0), f(1), f(2), f(3))),
        s => Err(PyValueError::new_err(format!(
            "{name}: expected shape [3, 3] or [4] (fx, fy, cx, cy), got {s:?}"
        ))),
    }
}

/// A uint8 `[H, W, 3]` array of an image.
pub fn rgb_out<'py>(py: Python<'py>, img: Rgb8Image) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let a = Array3::from_shape_vec((img.height, img.width, 3), img.data)
        .map_err(|e| PyValueError::new_err(format!("image: {e}")))?;
    Ok(a.into_pyarray(py))
}

/// A float32 `[H, W]` array of a depth map (metres).
pub fn depth_out<'py>(py: Python<'py>, d: DepthMap) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let a = Array2::from_shape_vec((d.height, d.width), d.data)
        .map_err(|e| PyValueError::new_err(format!("depth: {e}")))?;
    Ok(a.into_pyarray(py))
}

/// A float32 `[N, 2]` array of pixel positions.
pub fn points_out<'py>(py: Python<'py>, p: &[[f32; 2]]) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let flat: Vec<f32> = p.iter().flatten().copied().collect();
    let a = Array2::from_shape_vec((p.len(), 2), flat)
        .map_err(|e| PyValueError::new_err(format!("points: {e}")))?;
    Ok(a.into_pyarray(py))
}

/// A float32 `[N, 7]` array of actions.
pub fn actions_out<'py>(py: Python<'py>, a: &[[f32; 7]]) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let flat: Vec<f32> = a.iter().flatten().copied().collect();
    let arr = Array2::from_shape_vec((a.len(), 7), flat)
        .map_err(|e| PyValueError::new_err(format!("actions: {e}")))?;
    Ok(arr.into_pyarray(py))
}

/// A 1-D array of a vector.
pub fn vector_out<'py, T: Element>(py: Python<'py>, v: Vec<T>) -> Bound<'py, PyArray1<T>> {
    Array1::from_vec(v).into_pyarray(py)
}
