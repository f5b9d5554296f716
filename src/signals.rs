//! Named physical values of the gateway output, mapped onto DBC messages.
