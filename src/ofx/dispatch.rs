//! The one entry point every plugin's `mainEntry` goes through.
//!
//! [`main_entry`] maps each action string onto a [`Plugin`] method returning a
//! [`Reply`] or an [`OfxError`]; a method the plugin does not implement replies
//! `kOfxStatReplyDefault`. Whatever happens inside — an error, a panic — the host gets a
//! status, never an unwinding panic: errors and panics become their status (panics
//! `kOfxStatFailed`) and a message through the message suite (a persistent error on an
//! instance, so that Nuke-like hosts flag the node).

use super::bindings::*;
use super::suites::{self, clear_persistent_message, post_message, set_persistent_message};
use super::suites::{Effect, OfxError, OfxResult, PropSet};
use std::ffi::{c_char, c_void, CStr};
use std::panic::{catch_unwind, AssertUnwindSafe};

/// How a handled action went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reply {
    /// `kOfxStatOK`: trapped and done.
    Ok,
    /// `kOfxStatReplyDefault`: the host's default behaviour applies.
    Default,
    /// `kOfxStatErrMissingHostFeature` without a message: the answer to describing the
    /// effect in a context it does not support, which the host then leaves out
    /// (ofxImageEffect.h, kOfxImageEffectActionDescribeInContext). Hosts try the contexts
    /// one after the other, so this is not an error to show the artist.
    UnsupportedContext,
}

/// The arguments of an instance action.
pub struct Args {
    pub effect: Effect,
    pub in_args: Option<PropSet>,
    pub out_args: Option<PropSet>,
}

impl Args {
    pub fn input(&self) -> OfxResult<PropSet> {
        self.in_args.ok_or_else(|| OfxError::status(kOfxStatErrBadHandle, "the action has no inArgs"))
    }
    pub fn output(&self) -> OfxResult<PropSet> {
        self.out_args.ok_or_else(|| OfxError::status(kOfxStatErrBadHandle, "the action has no outArgs"))
    }
}

/// An image effect plugin. Instances are created in `kOfxActionCreateInstance`, kept
/// behind `kOfxPropInstanceData` and shared by render threads (hence `Sync`).
pub trait Plugin: 'static {
    type Instance: Send + Sync + 'static;

    fn describe(effect: Effect) -> OfxResult<()>;
    fn describe_in_context(effect: Effect, in_args: PropSet) -> OfxResult<()>;
    fn create_instance(effect: Effect) -> OfxResult<Self::Instance>;

    fn clip_preferences(_i: &Self::Instance, _a: &Args) -> OfxResult<Reply> {
        Ok(Reply::Default)
    }
    fn region_of_definition(_i: &Self::Instance, _a: &Args) -> OfxResult<Reply> {
        Ok(Reply::Default)
    }
    fn regions_of_interest(_i: &Self::Instance, _a: &Args) -> OfxResult<Reply> {
        Ok(Reply::Default)
    }
    fn is_identity(_i: &Self::Instance, _a: &Args) -> OfxResult<Reply> {
        Ok(Reply::Default)
    }
    fn render(i: &Self::Instance, a: &Args) -> OfxResult<()>;
    fn instance_changed(_i: &Self::Instance, _a: &Args) -> OfxResult<Reply> {
        Ok(Reply::Default)
    }
    fn purge_caches(_i: &Self::Instance) {}
}

fn instance<P: Plugin>(effect: Effect) -> OfxResult<&'static P::Instance> {
    let p = effect.props()?.get_pointer(kOfxPropInstanceData, 0)?;
    // SAFETY: the pointer was set by `create` below to a boxed `P::Instance`, which lives
    // until kOfxActionDestroyInstance; the host does not run other actions on an instance
    // while destroying it (ofxCore.h).
    unsafe { (p as *const P::Instance).as_ref() }
        .ok_or_else(|| OfxError::status(kOfxStatErrBadHandle, "the instance has no instance data"))
}

fn dispatch<P: Plugin>(action: &str, handle: *const c_void, in_args: PropSet, out_args: PropSet) -> OfxResult<Reply> {
    match action {
        kOfxActionLoad => {
            suites::load()?;
            return Ok(Reply::Ok);
        }
        kOfxActionUnload => {
            suites::unload();
            return Ok(Reply::Ok);
        }
        _ => {}
    }
    // SAFETY: every other action's handle is the effect (descriptor or instance).
    let effect = unsafe { Effect::from_raw(handle)? };
    let opt = |p: PropSet| (!p.0.is_null()).then_some(p);
    let args = Args { effect, in_args: opt(in_args), out_args: opt(out_args) };
    match action {
        kOfxActionDescribe => P::describe(effect).map(|_| Reply::Ok),
        kOfxImageEffectActionDescribeInContext => {
            let in_args = args.input()?;
            // A host that does not say the context gets the one context every node has.
            match in_args.get_string(kOfxImageEffectPropContext, 0) {
                Ok(context) if !crate::ofx::SUPPORTED_CONTEXTS.contains(&context.as_str()) => {
                    Ok(Reply::UnsupportedContext)
                }
                _ => P::describe_in_context(effect, in_args).map(|_| Reply::Ok),
            }
        }
        kOfxActionCreateInstance => {
            let inst = Box::new(P::create_instance(effect)?);
            let raw = Box::into_raw(inst);
            if let Err(e) = effect.props().and_then(|p| p.set_pointer(kOfxPropInstanceData, 0, raw as *mut c_void)) {
                // SAFETY: `raw` came from Box::into_raw just above and was not handed out.
                drop(unsafe { Box::from_raw(raw) });
                return Err(e);
            }
            Ok(Reply::Ok)
        }
        kOfxActionDestroyInstance => {
            let props = effect.props()?;
            let p = props.get_pointer(kOfxPropInstanceData, 0)?;
            if !p.is_null() {
                props.set_pointer(kOfxPropInstanceData, 0, std::ptr::null_mut())?;
                // SAFETY: set by kOfxActionCreateInstance from Box::into_raw; cleared above
                // so it is freed once.
                drop(unsafe { Box::from_raw(p as *mut P::Instance) });
            }
            Ok(Reply::Ok)
        }
        kOfxImageEffectActionGetClipPreferences => P::clip_preferences(instance::<P>(effect)?, &args),
        kOfxImageEffectActionGetRegionOfDefinition => P::region_of_definition(instance::<P>(effect)?, &args),
        kOfxImageEffectActionGetRegionsOfInterest => P::regions_of_interest(instance::<P>(effect)?, &args),
        kOfxImageEffectActionIsIdentity => P::is_identity(instance::<P>(effect)?, &args),
        kOfxImageEffectActionRender => {
            P::render(instance::<P>(effect)?, &args)?;
            clear_persistent_message(effect);
            Ok(Reply::Ok)
        }
        kOfxActionInstanceChanged => P::instance_changed(instance::<P>(effect)?, &args),
        kOfxActionPurgeCaches => {
            P::purge_caches(instance::<P>(effect)?);
            Ok(Reply::Ok)
        }
        _ => Ok(Reply::Default),
    }
}

/// Actions whose handle is an instance (errors become its persistent message).
fn is_instance_action(action: &str) -> bool {
    !matches!(action, kOfxActionLoad | kOfxActionUnload | kOfxActionDescribe | kOfxImageEffectActionDescribeInContext)
}

/// The body of every plugin's `mainEntry`.
///
/// # Safety
/// The arguments are what an OFX host passes to `mainEntry` (ofxCore.h): a NUL-terminated
/// action string, and handles valid for the action.
pub unsafe fn main_entry<P: Plugin>(
    action: *const c_char,
    handle: *const c_void,
    in_args: OfxPropertySetHandle,
    out_args: OfxPropertySetHandle,
) -> OfxStatus {
    let outcome = catch_unwind(AssertUnwindSafe(|| {
        if action.is_null() {
            return (Err(OfxError::status(kOfxStatErrValue, "NULL action")), String::new());
        }
        // SAFETY: the host passes a NUL-terminated action string.
        let action = unsafe { CStr::from_ptr(action) }.to_string_lossy().into_owned();
        (dispatch::<P>(&action, handle, PropSet(in_args), PropSet(out_args)), action)
    }));
    let (error, action) = match outcome {
        Ok((Ok(Reply::Ok), _)) => return kOfxStatOK,
        Ok((Ok(Reply::Default), _)) => return kOfxStatReplyDefault,
        Ok((Ok(Reply::UnsupportedContext), _)) => return kOfxStatErrMissingHostFeature,
        Ok((Err(e), action)) => (e, action),
        Err(payload) => {
            let what = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "panic".into());
            (OfxError::failed(format!("internal error: {what}")), String::new())
        }
    };
    let _ = catch_unwind(AssertUnwindSafe(|| {
        let text = format!("shapecomp: {}", error.message);
        // SAFETY: the handle is the action's effect handle, or NULL.
        let effect = unsafe { Effect::from_raw(handle) }.ok();
        match effect {
            Some(e) if is_instance_action(&action) => {
                let _ = set_persistent_message(e, kOfxMessageError, &text);
            }
            _ => {
                let _ = post_message(effect, kOfxMessageError, &text);
            }
        }
    }));
    if error.status == kOfxStatOK || error.status == kOfxStatReplyDefault {
        kOfxStatFailed
    } else {
        error.status
    }
}
