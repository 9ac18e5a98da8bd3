//! The teacher's weights: a copy of the student at step 0, then an EMA of its parameters.

use std::collections::HashMap;

use candle_core::Tensor;
use candle_nn::VarMap;
use frnet::params::is_parameter;

/// The student's tensors by name (cloned handles, so the two maps are never locked together).
fn tensors(vars: &VarMap, all: bool) -> HashMap<String, Tensor> {
    let data = vars.data().lock().unwrap();
    data.iter()
        .filter(|(n, _)| all || is_parameter(n))
        .map(|(n, v)| (n.clone(), v.as_tensor().detach()))
        .collect()
}

/// The teacher variable for every student tensor, or an error naming the first missing one.
fn for_each_pair(
    teacher: &VarMap,
    student: HashMap<String, Tensor>,
    mut f: impl FnMut(&candle_core::Var, &Tensor) -> candle_core::Result<()>,
) -> candle_core::Result<()> {
    let data = teacher.data().lock().unwrap();
    for (name, s) in &student {
        let t = data
            .get(name)
            .ok_or_else(|| candle_core::Error::msg(format!("teacher has no variable {name}")))?;
        f(t, s)?;
    }
    Ok(())
}

/// teacher ← student for every variable, BN running statistics included (mmdet's
/// MeanTeacherHook does a momentum-1 update before training).
pub fn copy_weights(teacher: &VarMap, student: &VarMap) -> candle_core::Result<()> {
    for_each_pair(teacher, tensors(student, true), |t, s| t.set(&s.copy()?))
}

/// teacher ← (1 − m)·teacher + m·student over parameters (BN running statistics are skipped).
///
/// `skip_buffer = True` in LaserMix's hook: the teacher's running statistics stay its own,
/// tracked by its own training-mode forwards (see [`crate::mean_teacher`]).
pub fn ema_update(teacher: &VarMap, student: &VarMap, momentum: f64) -> candle_core::Result<()> {
    for_each_pair(teacher, tensors(student, false), |t, s| {
        let next = (t.as_tensor().detach().affine(1.0 - momentum, 0.0)? + s.affine(momentum, 0.0)?)?;
        t.set(&next)
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device};
    use candle_nn::Init;

    fn map(w: &[f32], rm: &[f32]) -> VarMap {
        let mut vars = VarMap::new();
        let dev = Device::Cpu;
        let w0 = vars.get(w.len(), "bn.weight", Init::Const(0.0), DType::F32, &dev).unwrap();
        let r0 = vars.get(rm.len(), "bn.running_mean", Init::Const(0.0), DType::F32, &dev).unwrap();
        vars.set(
            [
                ("bn.weight", Tensor::new(w, &dev).unwrap()),
                ("bn.running_mean", Tensor::new(rm, &dev).unwrap()),
            ]
            .into_iter(),
        )
        .unwrap();
        drop((w0, r0));
        vars
    }

    fn get(vars: &VarMap, name: &str) -> Vec<f32> {
        vars.data().lock().unwrap()[name].as_tensor().to_vec1().unwrap()
    }

    #[test]
    fn ema_matches_hand_computation_and_skips_running_stats() {
        let (tw, sw) = ([1.0f32, -2.0, 0.5], [3.0f32, 4.0, -0.25]);
        let teacher = map(&tw, &[10.0, 20.0]);
        let student = map(&sw, &[-1.0, -2.0]);
        ema_update(&teacher, &student, 0.01).unwrap();
        let want: Vec<f32> = tw.iter().zip(&sw).map(|(t, s)| t * 0.99f32 + s * 0.01f32).collect();
        assert_eq!(get(&teacher, "bn.weight"), want);
        assert_eq!(get(&teacher, "bn.running_mean"), vec![10.0, 20.0]);
        assert_eq!(get(&student, "bn.weight"), sw.to_vec(), "the student is read only");
        // Momentum 1 is a copy of the parameters; the copy at step 0 also takes the statistics.
        ema_update(&teacher, &student, 1.0).unwrap();
        assert_eq!(get(&teacher, "bn.weight"), sw.to_vec());
        copy_weights(&teacher, &student).unwrap();
        assert_eq!(get(&teacher, "bn.running_mean"), vec![-1.0, -2.0]);
    }
}
